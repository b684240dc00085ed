//! Inference of the segmentation networks: class logits / labels of a panorama (student,
//! or the teacher applied directly), of a perspective view (teacher), and the paper's
//! baseline that segments 14 perspective views with the teacher and merges them into the
//! panorama by per-pixel voting (the views' geometry is computed once per panorama size
//! and kept).

use crate::data::{input_tensor, pano_elevation};
use crate::error::{LearnError, Result};
use crate::loss::argmax_confidence;
use crate::net::Net;
use crate::views::{crop, view_elevation, voting_views};
use pano_core::perspective::{back_project_nearest, PerspectiveView};
use pano_core::semantic::NUM_CLASSES;
use pano_core::{Grid, Image};
use std::sync::{Arc, Mutex};

/// A segmentation network ready for inference.
pub struct Segmenter {
    pub net: Net,
    /// The voting baseline's views for the last panorama size it ran at.
    voting: Mutex<Option<Arc<VotingTables>>>,
}

/// The fixed geometry of the voting baseline at one panorama size.
struct VotingTables {
    height: usize,
    width: usize,
    views: Vec<VotingView>,
}

struct VotingView {
    view: PerspectiveView,
    /// Ray elevation of each view pixel (the network's elevation channel).
    elevation: Vec<f32>,
    /// For each panorama pixel, the nearest view pixel that sees it ([`UNSEEN`] if none).
    nearest: Vec<u32>,
}

const UNSEEN: u32 = u32::MAX;

impl VotingTables {
    fn new(views: Vec<PerspectiveView>, height: usize, width: usize) -> VotingTables {
        let views = views
            .into_iter()
            .map(|view| {
                let n = (view.height * view.width) as u32;
                let ids = Grid::from_vec(view.height, view.width, (0..n).collect());
                VotingView {
                    view,
                    elevation: view_elevation(&view),
                    nearest: back_project_nearest(&ids, &view, height, width)
                        .data
                        .into_iter()
                        .map(|k| k.unwrap_or(UNSEEN))
                        .collect(),
                }
            })
            .collect();
        VotingTables {
            height,
            width,
            views,
        }
    }
}

impl Segmenter {
    pub fn new(net: Net) -> Result<Segmenter> {
        let u = &net.spec.unet;
        if u.out_channels != NUM_CLASSES
            || u.in_channels != 3 + usize::from(net.spec.elevation_input)
        {
            return Err(LearnError::Model(format!(
                "not a segmentation network: {} -> {} channels",
                u.in_channels, u.out_channels
            )));
        }
        Ok(Segmenter {
            net,
            voting: Mutex::new(None),
        })
    }

    /// Labels and confidences of a panorama (sRGB floats).
    pub fn segment_pano(&self, img: &Image) -> Result<(Grid<u8>, Vec<f32>)> {
        self.net.check_size(img.height, img.width)?;
        let el = pano_elevation(img.height, img.width);
        let x = input_tensor(img, self.net.spec.elevation_input.then_some(&el[..]))?;
        let logits = self.net.infer(&x)?;
        let (l, c) = argmax_confidence(&logits)?;
        Ok((Grid::from_vec(img.height, img.width, l), c))
    }

    /// Labels and confidences of a perspective view image with its ray elevations.
    pub fn segment_view(&self, view_img: &Image, elevation: &[f32]) -> Result<(Vec<u8>, Vec<f32>)> {
        self.net.check_size(view_img.height, view_img.width)?;
        let x = input_tensor(view_img, self.net.spec.elevation_input.then_some(elevation))?;
        argmax_confidence(&self.net.infer(&x)?)
    }

    /// The 14-view baseline: each view segmented, panorama pixels take the class with the
    /// most votes among the views that see them (ties: the larger summed confidence).
    /// Views are `h/4` pixels square: the angular resolution of the teacher's training
    /// crops (64 px over 80-120 deg from 256-row panoramas).
    pub fn segment_by_voting(&self, img: &Image) -> Result<Grid<u8>> {
        let (h, w) = (img.height, img.width);
        let m = self.net.size_multiple();
        let size = ((h / 4).max(m) / m) * m;
        let tables = self.voting_tables(size, h, w);
        let mut votes = vec![[0f32; NUM_CLASSES]; h * w];
        for v in &tables.views {
            let (vi, _) = crop(img, None, &v.view);
            let (labels, conf) = self.segment_view(&vi, &v.elevation)?;
            // One vote (plus a confidence tie-breaker below 1e-3) for the label of the
            // nearest view pixel.
            for (vote, &k) in votes.iter_mut().zip(&v.nearest) {
                if k == UNSEEN {
                    continue;
                }
                let c = labels[k as usize] as usize;
                if c < NUM_CLASSES {
                    vote[c] += 1.0 + 1e-3 * conf[k as usize];
                }
            }
        }
        let data = votes
            .iter()
            .map(|v| {
                let mut best = (pano_core::semantic::WALL, -1.0f32);
                for (k, &s) in v.iter().enumerate() {
                    if s > best.1 {
                        best = (k as u8, s);
                    }
                }
                best.0
            })
            .collect();
        Ok(Grid::from_vec(h, w, data))
    }

    /// The voting views of `size` pixels for an `h x w` panorama, built on first use at
    /// that panorama size.
    fn voting_tables(&self, size: usize, h: usize, w: usize) -> Arc<VotingTables> {
        let mut cached = self.voting.lock().unwrap_or_else(|e| e.into_inner());
        match cached.as_ref() {
            Some(t) if (t.height, t.width) == (h, w) => t.clone(),
            _ => {
                let t = Arc::new(VotingTables::new(voting_views(size), h, w));
                *cached = Some(t.clone());
                t
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::NetSpec;

    fn pano(h: usize) -> Image {
        let mut img = Image::new(h, 2 * h, 3);
        for (k, v) in img.data.iter_mut().enumerate() {
            *v = ((k * 7919) % 1000) as f32 / 1000.0;
        }
        img
    }

    #[test]
    fn voting_tables_follow_the_panorama_size() {
        let net = Net::new(NetSpec::segmentation(vec![8, 16], 16), 1).expect("net");
        let seg = Segmenter::new(net).expect("segmenter");
        let (small, large) = (pano(32), pano(64));
        let first = seg.segment_by_voting(&small).expect("vote");
        let other = seg.segment_by_voting(&large).expect("vote");
        assert_eq!((other.height, other.width), (64, 128));
        assert_eq!(
            seg.segment_by_voting(&small).expect("vote").data,
            first.data
        );
    }
}
