//! `pano-synth`: procedural empty rooms and a physically based renderer with ground truth.
//!
//! A scene is drawn from a random stream seeded by `(seed, index)` ([`generate`]): a
//! rectangular or L-shaped room with windows, doors, lamps, baseboards, materials, a sky and
//! (often) a sun; with `SynthConfig::hall_fraction`, a share of them are large open spaces
//! ([`generate::hall_of`]). It is lit by analytic area lights (windows, lamps, open doors), a sun disk
//! with exact visibility through the window glass, and a radiosity solve for the indirect
//! light ([`lighting`], [`radiosity`], [`lightmap`]), then rendered per pixel with a GGX
//! glossy floor ([`render`]) and passed through a camera ([`camera`]).
//!
//! Outputs follow `CONVENTIONS.md`: the four components are additive in the 8-bit sRGB
//! space (`spec = I8 - D8`, `sunlight = D8 - A8` from the clean render), the `*_hdr.exr` are
//! linear in camera units (1 = clip, `rgb_clean = sRGB(clip(image_hdr))`), and `rgb.png` is
//! the clean image with camera noise and a JPEG round trip, so it differs from
//! `diffuse + spec` by that noise only. The same `(seed, index)` gives byte-identical files
//! on any machine and any thread count (portable `libm` math, hashed per-pixel samples).

pub mod camera;
pub mod camera_fx;
pub mod edit;
pub mod env;
pub mod error;
pub mod fittings;
pub mod floors;
pub mod frames;
pub mod furnish;
pub mod generate;
pub mod kind;
pub mod lighting;
pub mod lightmap;
pub mod materials;
pub mod math;
pub mod noise;
pub mod objects;
pub mod outdoor;
pub mod radiosity;
pub mod render;
pub mod rng;
pub mod scene;
pub mod sheet;
pub mod texture;
pub mod trace;
pub mod walls;

pub use error::SynthError;
pub use frames::SunTruth;
pub use pano_core::layout::Layout;

use pano_core::{io, semantic, Grid, Image};
use rand::Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What to render and how finely.
#[derive(Clone, Debug)]
pub struct SynthConfig {
    pub height: usize,
    pub width: usize,
    /// Folder of CC0 floor textures (`.jpg`/`.png`); procedural materials only when `None`.
    pub textures_dir: Option<PathBuf>,
    /// Folder of outdoor HDR panoramas (`.hdr`/`.exr`) shown through the windows; the
    /// procedural sky only when `None`.
    pub outdoor_dir: Option<PathBuf>,
    /// Sub-pixel rays per axis (2 = 4 rays per pixel).
    pub supersampling: usize,
    /// GGX reflection rays per sub-pixel ray on the glossy floor.
    pub spec_samples: usize,
    /// Node spacing (metres) of the direct-light maps.
    pub lightmap_step: f64,
    /// Node spacing (metres) of the indirect-light gather.
    pub indirect_step: f64,
    /// Radiosity patch size (metres).
    pub patch_size: f64,
    /// Share of the scenes drawn as large open spaces ([`generate::hall_of`]); 0 (the
    /// default) keeps every scene as it was before halls existed.
    pub hall_fraction: f64,
}

impl SynthConfig {
    /// Defaults for an `height x width` panorama.
    pub fn new(height: usize, width: usize) -> SynthConfig {
        SynthConfig {
            height,
            width,
            textures_dir: None,
            outdoor_dir: None,
            supersampling: 2,
            // Above 512 rows a pixel is small and noise averages out over neighbours.
            spec_samples: if height > 512 { 4 } else { 8 },
            lightmap_step: 0.05,
            indirect_step: 0.25,
            patch_size: 0.3,
            hall_fraction: 0.0,
        }
    }

    /// Checks the size (2:1, at least 16x32) and the sampling parameters.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.width != 2 * self.height || self.height < 16 || self.height > 8192 {
            return Err(SynthError::BadSize {
                height: self.height,
                width: self.width,
            });
        }
        if !(1..=8).contains(&self.supersampling) || !(1..=256).contains(&self.spec_samples) {
            return Err(SynthError::BadConfig(format!(
                "supersampling {} must be 1..8 and spec_samples {} 1..256",
                self.supersampling, self.spec_samples
            )));
        }
        if !(0.0..=1.0).contains(&self.hall_fraction) {
            return Err(SynthError::BadConfig(format!(
                "hall fraction {} must lie in 0..1",
                self.hall_fraction
            )));
        }
        let steps = [self.lightmap_step, self.indirect_step, self.patch_size];
        if steps.iter().any(|s| !(0.005..=2.0).contains(s)) {
            return Err(SynthError::BadConfig(format!(
                "grid steps {steps:?} must lie in 0.005..2 m"
            )));
        }
        Ok(())
    }
}

/// Descriptive facts about a scene, written as `scene.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SceneInfo {
    pub id: String,
    pub seed: u64,
    pub index: u64,
    pub height: usize,
    pub width: usize,
    pub l_shaped: bool,
    /// A large open space ([`generate::hall_of`], `SynthConfig::hall_fraction`).
    pub hall: bool,
    pub floor: String,
    pub floor_texture: Option<String>,
    pub floor_roughness: Option<f64>,
    pub windows: usize,
    pub doors: usize,
    pub open_doors: usize,
    pub lamps: usize,
    pub sun: bool,
    pub exposure: f32,
    pub jpeg_quality: u8,
    pub radiosity_patches: usize,
    pub radiosity_iterations: usize,
    /// Kinds of the objects in the room (cabinet, stair, fan_blade, ...).
    pub objects: Vec<String>,
    pub closets: usize,
    pub blinds: usize,
    /// The outdoor HDR panorama behind the windows, if one was used.
    pub outdoor_env: Option<String>,
    pub wall_texture: String,
    /// Fraction of pixels whose clean 8-bit value is 255 in some channel.
    pub clipped_fraction: f32,
}

/// One rendered scene with all its ground truth.
#[derive(Clone, Debug)]
pub struct Scene {
    pub id: String,
    /// Camera output, sRGB in [0, 1] (8-bit values), after noise and JPEG.
    pub rgb: Image,
    pub semantic: Grid<u8>,
    /// Components as 8-bit-valued sRGB floats, additive: `I8 = diffuse + spec`,
    /// `diffuse = ambient + sunlight` exactly (`I8` = clean image).
    pub diffuse: Image,
    pub ambient: Image,
    pub spec: Image,
    pub sunlight: Image,
    /// Linear camera units (1 = clip): `image = diffuse + spec`, `diffuse = ambient + sun`.
    pub image_hdr: Image,
    pub diffuse_hdr: Image,
    pub ambient_hdr: Image,
    pub spec_hdr: Image,
    pub sunlight_hdr: Image,
    /// 255 where the direct sun's luminance exceeds [`SUN_MASK_THRESHOLD`] (camera units).
    pub sun_mask: Grid<u8>,
    /// 255 where the smoothed 8-bit specular reaches [`SPEC_MASK_THRESHOLD`] ([`spec_mask_of`]).
    pub spec_mask: Grid<u8>,
    pub sun: SunTruth,
    pub layout: Layout,
    /// The objects standing in the room, written into `layout.json` as `objects`.
    pub objects: Vec<objects::ObjectTruth>,
    /// The windows with blinds, written into `layout.json` as `blinds`.
    pub blinds: Vec<BlindTruth>,
    pub info: SceneInfo,
}

/// Direct-sun luminance (linear camera units) above which a pixel is in `gt_sun_mask.png`.
pub const SUN_MASK_THRESHOLD: f32 = 0.002;
/// 8-bit specular code (3x3 mean of the largest channel) from which a pixel is in
/// `gt_spec_mask.png`.
pub const SPEC_MASK_THRESHOLD: f32 = 8.0;

/// `gt_spec_mask.png` from the per-pixel largest channel of the 8-bit specular (codes
/// 0..255 as floats): 255 where its 3x3 mean (wrapping) reaches [`SPEC_MASK_THRESHOLD`].
pub fn spec_mask_of(spec_max_codes: &Image) -> Grid<u8> {
    let m = pano_core::filters::box_blur(spec_max_codes, 1);
    Grid::from_vec(
        m.height,
        m.width,
        m.data
            .iter()
            .map(|&v| {
                if v >= SPEC_MASK_THRESHOLD - 1e-3 {
                    255
                } else {
                    0
                }
            })
            .collect(),
    )
}

/// The folder name of scene `index` of run `seed`.
pub fn scene_id(seed: u64, index: u64) -> String {
    format!("synth_s{seed}_{index:06}")
}

/// A renderer with its textures loaded once.
pub struct Synth {
    pub cfg: SynthConfig,
    textures: Vec<Arc<texture::Texture>>,
    envs: Vec<Arc<env::EnvMap>>,
}

impl Synth {
    /// Validates the configuration and loads the textures.
    pub fn new(cfg: SynthConfig) -> Result<Synth, SynthError> {
        cfg.validate()?;
        let textures = match &cfg.textures_dir {
            Some(d) => texture::load_dir(d)?.into_iter().map(Arc::new).collect(),
            None => vec![],
        };
        let envs = match &cfg.outdoor_dir {
            Some(d) => env::load_dir(d)?,
            None => vec![],
        };
        Ok(Synth {
            cfg,
            textures,
            envs,
        })
    }

    /// Names of the loaded outdoor panoramas.
    pub fn outdoor_names(&self) -> Vec<String> {
        self.envs.iter().map(|e| e.name.clone()).collect()
    }

    /// Names of the loaded textures.
    pub fn texture_names(&self) -> Vec<String> {
        self.textures.iter().map(|t| t.name.clone()).collect()
    }

    /// The scene description of `(seed, index)` (base room and its furnishing), before any
    /// lighting is solved: cheap, for tests and tools that look at what a scene holds.
    pub fn describe(&self, seed: u64, index: u64) -> scene::SceneDesc {
        self.describe_with_rng(seed, index).0
    }

    fn describe_with_rng(
        &self,
        seed: u64,
        index: u64,
    ) -> (scene::SceneDesc, rand_chacha::ChaCha8Rng) {
        let mut rng = rng::scene_rng(seed, index);
        let salt = rng::hash(&[seed, index, 0x5A17]);
        let mut desc = generate::generate(&mut rng, salt, &self.textures, self.cfg.hall_fraction);
        furnish::furnish(&mut desc, salt, &self.envs);
        (desc, rng)
    }

    /// The scene description of `(seed, index)` with its lighting solved (for tests and
    /// tools that need the room-frame scene).
    pub fn prepare(
        &self,
        seed: u64,
        index: u64,
    ) -> (scene::SceneDesc, radiosity::Radiosity, lightmap::Lightmaps) {
        self.prepare_with(seed, index, |_| {})
    }

    /// [`Synth::prepare`] with the scene description changed by `edit` before the
    /// lighting is solved (the staging edits of [`edit`]).
    pub fn prepare_with(
        &self,
        seed: u64,
        index: u64,
        edit: impl FnOnce(&mut scene::SceneDesc),
    ) -> (scene::SceneDesc, radiosity::Radiosity, lightmap::Lightmaps) {
        let (mut desc, mut rng) = self.describe_with_rng(seed, index);
        edit(&mut desc);
        let patches = radiosity::build_patches(&desc, self.cfg.patch_size);
        let rad = radiosity::solve(&desc, patches);
        // Open doors look onto a dimmer space, lit as a fraction of the room's walls.
        let wall_l = rad.mean_wall_radiance();
        for i in 0..desc.doors.len() {
            let f = rng.random_range(0.2..0.55f32);
            let tint = scene::Rgb::new(
                rng.random_range(0.9..1.1),
                1.0,
                rng.random_range(0.85..1.05),
            );
            let door = &mut desc.doors[i];
            door.dim_radiance = wall_l * tint * f;
            if door.open {
                // The opening inside the casing (which runs along the sides and the top).
                let (r, c) = (door.rect, door.casing);
                let opening = scene::Rect {
                    u0: r.u0 + c,
                    u1: r.u1 - c,
                    z0: 0.0,
                    z1: r.z1 - c,
                };
                let w = &desc.walls[door.wall];
                desc.emitters.push(scene::Emitter {
                    polygon: w.corners(&opening).to_vec(),
                    normal: w.normal3(),
                    radiance: door.dim_radiance,
                });
            }
        }
        let lm = lightmap::build(&desc, &rad, self.cfg.lightmap_step, self.cfg.indirect_step);
        (desc, rad, lm)
    }

    /// Renders scene `index` of run `seed`.
    pub fn render(&self, seed: u64, index: u64) -> Result<Scene, SynthError> {
        self.render_parts(seed, index, |_| {}).map(|r| r.0)
    }

    /// [`Synth::render`], also returning what an edited re-render of the room needs to be
    /// photographed by the same camera: `keep_linear` receives the linear render before the
    /// camera's look is applied, and the look's tone-curve pivot is returned.
    pub(crate) fn render_parts(
        &self,
        seed: u64,
        index: u64,
        keep_linear: impl FnOnce(&render::LinearRender),
    ) -> Result<(Scene, f32), SynthError> {
        let (h, w) = (self.cfg.height, self.cfg.width);
        let (desc, rad, lm) = self.prepare(seed, index);
        let mut lin = render::render(&desc, &lm, &self.render_params());
        keep_linear(&lin);
        let pivot = desc
            .camera_fx
            .apply(&mut lin, h, w, desc.camera_params.exposure_target);
        let ex = camera::expose(&lin, &desc.camera_params, h, w);
        let i8c = camera::codes(&ex.image);
        let d8c = camera::codes(&ex.diffuse);
        let a8c = camera::codes(&ex.ambient);
        let spec8: Vec<u8> = i8c
            .iter()
            .zip(&d8c)
            .map(|(i, d)| i.saturating_sub(*d))
            .collect();
        let sun8: Vec<u8> = d8c
            .iter()
            .zip(&a8c)
            .map(|(d, a)| d.saturating_sub(*a))
            .collect();
        let rgb = camera::camera_rgb(
            &ex.image,
            &desc.camera_params,
            rng::hash(&[desc.salt, 0xCA3]),
        )?;
        let sun_lum = ex.sunlight.luminance();
        let sun_mask = Grid::from_vec(
            h,
            w,
            sun_lum
                .data
                .iter()
                .map(|&l| if l > SUN_MASK_THRESHOLD { 255 } else { 0 })
                .collect(),
        );
        // The specular mask thresholds the 3x3 mean of the largest 8-bit specular channel,
        // so that the Monte Carlo noise of the glossy lobe does not speckle its edges.
        let spec_max = Image::from_vec(
            h,
            w,
            1,
            spec8
                .chunks_exact(3)
                .map(|c| c.iter().copied().max().unwrap_or(0) as f32)
                .collect(),
        );
        let spec_mask = spec_mask_of(&spec_max);
        let sunlit = sun_mask.data.iter().filter(|&&v| v > 0).count();
        let clipped =
            i8c.chunks_exact(3).filter(|c| c.contains(&255)).count() as f32 / (h * w) as f32;
        let id = scene_id(seed, index);
        let info = SceneInfo {
            id: id.clone(),
            seed,
            index,
            height: h,
            width: w,
            l_shaped: !desc.convex,
            hall: generate::hall_of(desc.salt, self.cfg.hall_fraction).is_some(),
            floor: match &desc.floor.pattern {
                materials::FloorPattern::Wood { .. } => "wood",
                materials::FloorPattern::Tiles { .. } => "tiles",
                materials::FloorPattern::Carpet { .. } => "carpet",
                materials::FloorPattern::Image { .. } => "texture",
                materials::FloorPattern::Staged { .. } => "staged",
                materials::FloorPattern::Laminate { .. } => "laminate",
                materials::FloorPattern::Concrete { .. } => "concrete",
            }
            .into(),
            floor_texture: desc.floor_texture_name.clone(),
            floor_roughness: desc.floor.roughness,
            windows: desc.windows.len(),
            doors: desc.doors.len(),
            open_doors: desc.doors.iter().filter(|d| d.open).count(),
            lamps: desc.lamps.len(),
            sun: desc.sun.is_some(),
            exposure: ex.exposure,
            jpeg_quality: desc.camera_params.jpeg_quality,
            radiosity_patches: rad.patches.len(),
            radiosity_iterations: rad.iterations,
            objects: desc.objects.iter().map(|o| o.kind.to_string()).collect(),
            closets: desc
                .doors
                .iter()
                .filter(|d| matches!(d.style, fittings::DoorStyle::Closet { .. }))
                .count(),
            blinds: desc.windows.iter().filter(|w| w.blind.is_some()).count(),
            outdoor_env: desc.outdoor.env.as_ref().map(|e| e.map.name.clone()),
            wall_texture: format!("{:?}", desc.wall_finish.texture),
            clipped_fraction: clipped,
        };
        let scene = Scene {
            id,
            rgb,
            semantic: Grid::from_vec(h, w, lin.semantic),
            diffuse: camera::codes_to_image(&d8c, h, w, 3),
            ambient: camera::codes_to_image(&a8c, h, w, 3),
            spec: camera::codes_to_image(&spec8, h, w, 3),
            sunlight: camera::codes_to_image(&sun8, h, w, 3),
            image_hdr: ex.image,
            diffuse_hdr: ex.diffuse,
            ambient_hdr: ex.ambient,
            spec_hdr: ex.spec,
            sunlight_hdr: ex.sunlight,
            sun_mask,
            spec_mask,
            sun: desc.sun_truth(sunlit),
            layout: desc.layout(),
            objects: desc.objects.iter().map(|o| o.truth(&desc)).collect(),
            blinds: desc
                .windows
                .iter()
                .enumerate()
                .filter_map(|(i, w)| {
                    w.blind.as_ref().map(|b| BlindTruth {
                        window: i,
                        bottom: b.bottom as f32,
                    })
                })
                .collect(),
            info,
        };
        Ok((scene, pivot))
    }

    pub(crate) fn render_params(&self) -> render::RenderParams {
        render::RenderParams {
            height: self.cfg.height,
            width: self.cfg.width,
            ss: self.cfg.supersampling,
            spec_samples: self.cfg.spec_samples,
        }
    }
}

/// Renders scene `index` of run `seed` (loads the textures each call; use [`Synth`] to
/// render many).
pub fn render_scene(cfg: &SynthConfig, seed: u64, index: u64) -> Result<Scene, SynthError> {
    Synth::new(cfg.clone())?.render(seed, index)
}

fn enc<T>(file: &str, r: Result<T, pano_core::ImageError>) -> Result<T, SynthError> {
    r.map_err(|source| SynthError::Encode {
        file: file.to_string(),
        source,
    })
}

fn json<T: Serialize>(file: &str, v: &T) -> Result<Vec<u8>, SynthError> {
    let mut s = serde_json::to_vec_pretty(v).map_err(|source| SynthError::Json {
        file: file.to_string(),
        source,
    })?;
    s.push(b'\n');
    Ok(s)
}

/// `layout.json`: the layout plus the objects in the room (an extra key).
#[derive(Serialize)]
struct LayoutFile<'a> {
    #[serde(flatten)]
    layout: &'a Layout,
    objects: &'a [objects::ObjectTruth],
    blinds: &'a [BlindTruth],
}

/// Blinds lowered over window `window`'s glass down to `bottom` metres above the floor.
#[derive(Clone, Debug, Serialize)]
pub struct BlindTruth {
    pub window: usize,
    pub bottom: f32,
}

impl Scene {
    fn layout_with_objects(&self) -> LayoutFile<'_> {
        LayoutFile {
            layout: &self.layout,
            objects: &self.objects,
            blinds: &self.blinds,
        }
    }

    /// Every output file of the scene, name -> bytes, per `CONVENTIONS.md` (encoded in
    /// parallel, returned in a fixed order).
    pub fn encode_files(&self) -> Result<Vec<(String, Vec<u8>)>, SynthError> {
        use rayon::prelude::*;
        enum Item<'a> {
            Png(&'a Image),
            Color,
            Gray(&'a Grid<u8>),
            Exr(&'a Image),
            Sun,
            Layout,
            Info,
        }
        let items: Vec<(&str, Item)> = vec![
            ("rgb.png", Item::Png(&self.rgb)),
            ("semantic.png", Item::Gray(&self.semantic)),
            ("semantic_color.png", Item::Color),
            ("diffuse.png", Item::Png(&self.diffuse)),
            ("ambient.png", Item::Png(&self.ambient)),
            ("spec.png", Item::Png(&self.spec)),
            ("sunlight.png", Item::Png(&self.sunlight)),
            ("image_hdr.exr", Item::Exr(&self.image_hdr)),
            ("diffuse_hdr.exr", Item::Exr(&self.diffuse_hdr)),
            ("ambient_hdr.exr", Item::Exr(&self.ambient_hdr)),
            ("gt_sun_mask.png", Item::Gray(&self.sun_mask)),
            ("gt_spec_mask.png", Item::Gray(&self.spec_mask)),
            ("sun.json", Item::Sun),
            ("layout.json", Item::Layout),
            ("scene.json", Item::Info),
        ];
        items
            .into_par_iter()
            .map(|(name, item)| {
                let bytes = match item {
                    Item::Png(img) => enc(name, io::encode_png8(img))?,
                    Item::Color => enc(name, io::encode_png8(&semantic::colorize(&self.semantic)))?,
                    Item::Gray(g) => enc(name, io::encode_gray8(g))?,
                    Item::Exr(img) => enc(name, io::encode_exr(img))?,
                    Item::Sun => json(name, &self.sun)?,
                    Item::Layout => json(name, &self.layout_with_objects())?,
                    Item::Info => json(name, &self.info)?,
                };
                Ok((name.to_string(), bytes))
            })
            .collect()
    }

    /// Writes every file into `dir` (created if needed).
    pub fn write_to(&self, dir: &Path) -> Result<(), SynthError> {
        std::fs::create_dir_all(dir).map_err(|source| SynthError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        for (name, bytes) in self.encode_files()? {
            let p = dir.join(&name);
            std::fs::write(&p, bytes).map_err(|source| SynthError::Io {
                path: p.display().to_string(),
                source,
            })?;
        }
        Ok(())
    }
}

impl Synth {
    /// Renders scenes `indices` of run `seed` in parallel (scenes and rows share the rayon
    /// pool) and hands each result to `sink` as it completes.
    pub fn render_many<F>(&self, seed: u64, indices: &[u64], sink: F)
    where
        F: Fn(u64, Result<Scene, SynthError>) + Sync,
    {
        use rayon::prelude::*;
        indices
            .par_iter()
            .for_each(|&k| sink(k, self.render(seed, k)));
    }
}

/// Runs `f` on a rayon pool of `threads` threads (0 = one per core) and returns its result
/// with the number of threads used.
pub fn with_threads<R: Send>(
    threads: usize,
    f: impl FnOnce() -> R + Send,
) -> Result<(R, usize), SynthError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| SynthError::BadConfig(format!("cannot start {threads} threads: {e}")))?;
    let n = pool.current_num_threads();
    Ok((pool.install(f), n))
}
