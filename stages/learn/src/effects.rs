//! Lighting-effects detection (paper section 5): a U-Net that predicts, from one sRGB
//! panorama, its specular component and its direct-sunlight component, both in the
//! 8-bit sRGB-encoded, additive space of CONVENTIONS (`I = diffuse + spec`,
//! `diffuse = ambient + sunlight`).
//!
//! The network reads RGB (minus 0.5) and the elevation channel of [`crate::data`] and,
//! in its mirrored form ([`MIRRORED_INPUTS`] channels), the panorama flipped upside down
//! after them: a glossy floor reflects what is above the horizon at the mirrored
//! elevation of the same column, further away in the image than a small U-Net's
//! receptive field reaches; the flipped copy puts it at the floor pixel itself. The
//! reflecting form ([`REFLECTED_INPUTS`] channels) also reads the floor's mirror image of
//! the room through the predicted layout ([`crate::reflection`]): the reflection at the row
//! where a glossy floor shows it, not at the flipped row. It writes six sigmoid channels:
//! specular RGB, then sunlight RGB. At inference the outputs
//! are made physically consistent: `0 <= spec <= I` and `0 <= sunlight <= I - spec`, so
//! `I - spec` and `I - spec - sunlight` are valid images for the removal stages.
//!
//! The network is fully convolutional: it runs at the size it is given, or (see
//! [`EffectsNet::predict_at`]) at a working height, the input area-resized to it and the
//! components area-resized back (area resizing is linear, so the components stay additive).

use crate::data::{input_tensor, pano_elevation};
use crate::error::{LearnError, Result};
use crate::net::{Net, NetSpec};
use crate::reflection::{floor_reflection, predicted_layout};
use candle_core::{Device, Tensor};
use pano_core::layout::Layout;
use pano_core::{resize, Grid, Image};

/// Output channels of the effects network: specular RGB, then sunlight RGB.
pub const OUTPUTS: usize = 6;

/// Input channels of the plain network: RGB and elevation.
pub const INPUTS: usize = 4;
/// Input channels of the mirrored network: RGB, elevation, and RGB flipped upside down.
pub const MIRRORED_INPUTS: usize = 7;
/// Input channels of the reflecting network: the mirrored network's, then the floor's
/// mirror image of the room ([`crate::reflection::floor_reflection`]).
pub const REFLECTED_INPUTS: usize = 10;

/// What the network reads besides RGB and elevation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum InputMode {
    /// Nothing else ([`INPUTS`] channels).
    Plain,
    /// The panorama flipped upside down ([`MIRRORED_INPUTS`]).
    Mirrored,
    /// The flipped panorama and the floor's mirror image through the layout
    /// ([`REFLECTED_INPUTS`]).
    Reflected,
}

impl InputMode {
    /// Input channels of the mode.
    pub fn channels(self) -> usize {
        match self {
            InputMode::Plain => INPUTS,
            InputMode::Mirrored => MIRRORED_INPUTS,
            InputMode::Reflected => REFLECTED_INPUTS,
        }
    }

    fn of_channels(c: usize) -> Option<InputMode> {
        [InputMode::Plain, InputMode::Mirrored, InputMode::Reflected]
            .into_iter()
            .find(|m| m.channels() == c)
    }
}

/// Initial bias of the output logits: sigmoid(-4) = 0.018, so a fresh network starts
/// from (almost) no lighting effect instead of half the image.
const OUT_BIAS_INIT: f32 = -4.0;

/// The two lighting-effect components of a panorama (sRGB-encoded, additive).
#[derive(Clone, Debug)]
pub struct Effects {
    pub spec: Image,
    pub sunlight: Image,
}

/// The lighting-effects network.
pub struct EffectsNet {
    pub net: Net,
}

impl NetSpec {
    /// The effects network: RGB + elevation (and what `mode` adds) in, specular and
    /// sunlight (sigmoid) out.
    pub fn effects(channels: Vec<usize>, bottleneck: usize, mode: InputMode) -> NetSpec {
        let mut s = NetSpec::segmentation(channels, bottleneck);
        s.unet.in_channels = mode.channels();
        s.unet.out_channels = OUTPUTS;
        s.unet.out_act = pano_nn::ops::Activation::Sigmoid;
        s
    }
}

/// Network input of an sRGB panorama: RGB - 0.5 and the elevation channel, `(1, h, w, 4)`;
/// [`InputMode::Mirrored`]: then RGB - 0.5 of the panorama flipped upside down, `(1, h, w,
/// 7)`; [`InputMode::Reflected`]: then the floor's mirror image `reflection` (sRGB, black
/// where there is none; all black when `None`: no layout, no floor to reflect in), `(1, h,
/// w, 10)`.
pub fn effects_input(rgb: &Image, mode: InputMode, reflection: Option<&Image>) -> Result<Tensor> {
    let elevation = pano_elevation(rgb.height, rgb.width);
    if mode == InputMode::Plain {
        return input_tensor(rgb, Some(&elevation));
    }
    if rgb.channels != 3 {
        return Err(LearnError::Data(format!(
            "expected RGB, got {} channels",
            rgb.channels
        )));
    }
    let (h, w) = (rgb.height, rgb.width);
    if let Some(r) = reflection {
        if (r.height, r.width, r.channels) != (h, w, 3) {
            return Err(LearnError::Data(format!(
                "reflection image {}x{}x{} for a {h}x{w} panorama",
                r.height, r.width, r.channels
            )));
        }
    }
    // One pass: each pixel's RGB - 0.5, its elevation, the RGB - 0.5 of the pixel in the
    // same column of the mirrored row, then its reflection.
    let c = mode.channels();
    let mut v = Vec::with_capacity(h * w * c);
    for i in 0..h {
        for j in 0..w {
            let (p, q) = (i * w + j, (h - 1 - i) * w + j);
            v.extend(rgb.data[3 * p..3 * p + 3].iter().map(|x| x - 0.5));
            v.push(elevation[p]);
            v.extend(rgb.data[3 * q..3 * q + 3].iter().map(|x| x - 0.5));
            if mode == InputMode::Reflected {
                match reflection {
                    Some(r) => v.extend_from_slice(&r.data[3 * p..3 * p + 3]),
                    None => v.extend_from_slice(&[0.0; 3]),
                }
            }
        }
    }
    Ok(Tensor::from_vec(v, (1, h, w, c), &Device::Cpu)?)
}

impl EffectsNet {
    /// Wraps a loaded network, refusing one that is not an effects network.
    pub fn new(net: Net) -> Result<EffectsNet> {
        let u = &net.spec.unet;
        if InputMode::of_channels(u.in_channels).is_none()
            || u.out_channels != OUTPUTS
            || !net.spec.elevation_input
        {
            return Err(LearnError::Model(
                "not a lighting-effects network (RGB + elevation [+ flipped RGB [+ reflection]] -> 6 channels)"
                    .into(),
            ));
        }
        Ok(EffectsNet { net })
    }

    /// What the network reads besides RGB and elevation.
    pub fn mode(&self) -> InputMode {
        InputMode::of_channels(self.net.spec.unet.in_channels).unwrap_or(InputMode::Plain)
    }

    /// The layout this network reads, from the panorama's predicted semantics: the `layout`
    /// stage's default estimate for a reflecting network ([`predicted_layout`]), `None`
    /// for the others (which read none) or when there is no floor. Tools that hold the
    /// predicted semantics rather than the `layout` stage's output call this.
    pub fn layout_for(&self, sem: &Grid<u8>) -> Option<Layout> {
        (self.mode() == InputMode::Reflected)
            .then(|| predicted_layout(sem))
            .flatten()
    }

    /// The same network reading more inputs (`mode` after its own): every parameter
    /// copied, the first convolution's weights for the new input channels zero, so it
    /// computes exactly what this one does until training moves them (fine-tuning).
    pub fn widened_to(&self, mode: InputMode) -> Result<EffectsNet> {
        if mode <= self.mode() {
            return Err(LearnError::Model(format!(
                "the network already reads {:?} inputs",
                self.mode()
            )));
        }
        let mut spec = self.net.spec.clone();
        spec.unet.in_channels = mode.channels();
        let wide = Net::new(spec, 0)?;
        {
            let poisoned = || LearnError::Model("poisoned VarMap".into());
            let src = self.net.vm.data().lock().map_err(|_| poisoned())?;
            let dst = wide.vm.data().lock().map_err(|_| poisoned())?;
            for (name, var) in dst.iter() {
                let old = src
                    .get(name)
                    .ok_or_else(|| LearnError::Model(format!("{name} missing")))?
                    .as_tensor()
                    .clone();
                let new = if old.dims() == var.dims() {
                    old
                } else {
                    // The first convolution, (cout, cin, k, k): zero weights for the new
                    // channels, appended after the old inputs.
                    let (co, ci, kh, kw) = old.dims4()?;
                    let zeros = Tensor::zeros(
                        (co, mode.channels() - ci, kh, kw),
                        old.dtype(),
                        &Device::Cpu,
                    )?;
                    Tensor::cat(&[old, zeros], 1)?
                };
                var.set(&new)?;
            }
        }
        EffectsNet::new(wide)
    }

    /// A freshly initialised network (seeded), its output biased toward no effect.
    pub fn fresh(
        channels: Vec<usize>,
        bottleneck: usize,
        mode: InputMode,
        seed: u64,
    ) -> Result<EffectsNet> {
        let net = Net::new(NetSpec::effects(channels, bottleneck, mode), seed)?;
        {
            let data = net
                .vm
                .data()
                .lock()
                .map_err(|_| LearnError::Model("poisoned VarMap".into()))?;
            let bias = data
                .get("out.bias")
                .ok_or_else(|| LearnError::Model("U-Net without out.bias".into()))?;
            bias.set(&Tensor::full(OUT_BIAS_INIT, OUTPUTS, &Device::Cpu)?)?;
        }
        EffectsNet::new(net)
    }

    /// Training forward pass on a `(n, h, w, 4)` input: `(spec, sunlight)`, each
    /// `(n, h, w, 3)` in (0, 1), with autograd.
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let y = self.net.forward(x)?;
        Ok((y.narrow(3, 0, 3)?, y.narrow(3, 3, 3)?))
    }

    /// The components of an sRGB panorama at its own size; `layout`, the room's predicted
    /// layout, is read by a reflecting network only (`None`: no floor to reflect in).
    pub fn predict(&self, rgb: &Image, layout: Option<&Layout>) -> Result<Effects> {
        self.net.check_size(rgb.height, rgb.width)?;
        self.predict_input(rgb, &self.input(rgb, layout)?)
    }

    /// The network input of an sRGB panorama at its own size: RGB, elevation and, for a
    /// reflecting network given a layout, the floor's mirror image. It depends on the
    /// network only through [`EffectsNet::mode`], so networks of one mode can share it.
    pub fn input(&self, rgb: &Image, layout: Option<&Layout>) -> Result<Tensor> {
        let reflection = match (self.mode(), layout) {
            (InputMode::Reflected, Some(l)) => Some(floor_reflection(rgb, l)),
            _ => None,
        };
        effects_input(rgb, self.mode(), reflection.as_ref())
    }

    /// The components of `rgb` from its network input `x` ([`EffectsNet::input`]).
    pub fn predict_input(&self, rgb: &Image, x: &Tensor) -> Result<Effects> {
        let y = self.net.infer(x)?;
        let y = y.flatten_all()?.to_vec1::<f32>()?;
        let n = rgb.height * rgb.width;
        let (mut spec, mut sun) = (Vec::with_capacity(3 * n), Vec::with_capacity(3 * n));
        for o in y.chunks_exact(OUTPUTS) {
            spec.extend_from_slice(&o[..3]);
            sun.extend_from_slice(&o[3..]);
        }
        let spec = Image::from_vec(rgb.height, rgb.width, 3, spec);
        let sunlight = Image::from_vec(rgb.height, rgb.width, 3, sun);
        Ok(consistent(rgb, spec, sunlight))
    }

    /// The components of an sRGB panorama, computed at working height `height` (the input
    /// area-resized to `height x 2 height`, the components area-resized back to the input's
    /// size); `None` or the input's own height runs at full size.
    pub fn predict_at(
        &self,
        rgb: &Image,
        layout: Option<&Layout>,
        height: Option<usize>,
    ) -> Result<Effects> {
        let small = working_image(rgb, height);
        let e = self.predict(small.as_ref().unwrap_or(rgb), layout)?;
        Ok(at_input_size(rgb, small.is_some(), e))
    }
}

/// The panorama area-resized to working height `height` (`height x 2 height`), or `None`
/// where it already has that height (or no height is asked for).
pub fn working_image(rgb: &Image, height: Option<usize>) -> Option<Image> {
    match height {
        Some(h) if h != rgb.height => Some(resize::resize_area(rgb, h, 2 * h)),
        _ => None,
    }
}

/// Components computed on [`working_image`] brought back to the input's size (area-resized
/// and made consistent with the input again); `resized`: whether they were computed on a
/// resized image at all.
pub fn at_input_size(rgb: &Image, resized: bool, e: Effects) -> Effects {
    if !resized {
        return e;
    }
    let up = |c: &Image| resize::resize_area(c, rgb.height, rgb.width);
    consistent(rgb, up(&e.spec), up(&e.sunlight))
}

/// Clamps the components so that `0 <= spec <= I` and `0 <= sunlight <= I - spec`.
pub fn consistent(rgb: &Image, mut spec: Image, mut sunlight: Image) -> Effects {
    for ((i, s), l) in rgb
        .data
        .iter()
        .zip(spec.data.iter_mut())
        .zip(sunlight.data.iter_mut())
    {
        *s = s.clamp(0.0, i.max(0.0));
        *l = l.clamp(0.0, (i - *s).max(0.0));
    }
    Effects { spec, sunlight }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textured(h: usize, w: usize) -> Image {
        let mut img = Image::new(h, w, 3);
        for (k, v) in img.data.iter_mut().enumerate() {
            *v = ((k * 37 % 101) as f32) / 100.0;
        }
        img
    }

    #[test]
    fn a_widened_network_computes_what_the_narrower_one_did() {
        let plain = EffectsNet::fresh(vec![8, 16], 16, InputMode::Plain, 5).expect("net");
        let mirrored = plain.widened_to(InputMode::Mirrored).expect("widen");
        let reflected = mirrored.widened_to(InputMode::Reflected).expect("widen");
        assert_eq!(mirrored.mode(), InputMode::Mirrored);
        assert_eq!(reflected.mode(), InputMode::Reflected);
        assert!(mirrored.widened_to(InputMode::Plain).is_err());
        let img = textured(16, 32);
        let room = crate::reflection::tests::square_room();
        let a = plain.predict(&img, None).expect("a");
        for b in [
            mirrored.predict(&img, None).expect("b"),
            reflected.predict(&img, Some(&room)).expect("c"),
        ] {
            for (x, y) in a.spec.data.iter().zip(&b.spec.data) {
                assert!((x - y).abs() < 1e-5, "{x} vs {y}");
            }
            for (x, y) in a.sunlight.data.iter().zip(&b.sunlight.data) {
                assert!((x - y).abs() < 1e-5, "{x} vs {y}");
            }
        }
    }

    #[test]
    fn only_a_reflecting_network_asks_for_the_layout() {
        // Floor below the horizon, walls above: a room the layout estimate can place.
        let (h, w) = (32, 64);
        let mut sem = Grid::new(h, w, pano_core::semantic::WALL);
        for k in (h * w * 3 / 4)..(h * w) {
            sem.data[k] = pano_core::semantic::FLOOR;
        }
        let plain = EffectsNet::fresh(vec![8, 16], 16, InputMode::Plain, 5).expect("net");
        let reflected = plain.widened_to(InputMode::Reflected).expect("widen");
        assert!(plain.layout_for(&sem).is_none());
        assert!(reflected.layout_for(&sem).is_some());
        let walls = Grid::new(h, w, pano_core::semantic::WALL);
        assert!(
            reflected.layout_for(&walls).is_none(),
            "no floor, no layout"
        );
    }

    #[test]
    fn the_mirrored_input_carries_the_flipped_panorama() {
        let img = textured(4, 8);
        let x = effects_input(&img, InputMode::Mirrored, None).expect("input");
        assert_eq!(x.dims(), &[1, 4, 8, MIRRORED_INPUTS]);
        let v = x
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("values");
        // Pixel (0, 2): its flipped channels are pixel (3, 2)'s RGB - 0.5.
        let at = (2 * MIRRORED_INPUTS)..(3 * MIRRORED_INPUTS);
        let p = &v[at];
        let src = &img.data[3 * (3 * 8 + 2)..3 * (3 * 8 + 2) + 3];
        for c in 0..3 {
            assert!((p[INPUTS + c] - (src[c] - 0.5)).abs() < 1e-6);
        }
    }
}
