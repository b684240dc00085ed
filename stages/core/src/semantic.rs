//! Semantic class ids and colours (`CONVENTIONS.md`, table "Semantic classes").

use crate::image::{Grid, Image};

pub const OTHER: u8 = 0;
pub const FLOOR: u8 = 1;
pub const CEILING: u8 = 2;
pub const WALL: u8 = 3;
pub const DOOR: u8 = 4;
pub const WINDOW: u8 = 5;
pub const LAMP: u8 = 6;
/// Number of classes.
pub const NUM_CLASSES: usize = 7;

/// Class names in id order.
pub const NAMES: [&str; NUM_CLASSES] = [
    "other", "floor", "ceiling", "wall", "door", "window", "lamp",
];

/// Colours of `semantic_color.png` in id order.
pub const COLORS: [[u8; 3]; NUM_CLASSES] = [
    [0, 0, 0],
    [152, 223, 138],
    [78, 71, 183],
    [174, 199, 232],
    [214, 39, 40],
    [197, 176, 213],
    [96, 207, 209],
];

/// The colour image of a class-id map, as floats in [0,1] (unknown ids are magenta).
pub fn colorize(sem: &Grid<u8>) -> Image {
    let mut out = Image::new(sem.height, sem.width, 3);
    for (px, &c) in out.data.chunks_exact_mut(3).zip(sem.data.iter()) {
        let rgb = COLORS.get(c as usize).copied().unwrap_or([255, 0, 255]);
        for k in 0..3 {
            px[k] = rgb[k] as f32 / 255.0;
        }
    }
    out
}

/// A mask of the pixels of one class.
pub fn class_mask(sem: &Grid<u8>, class: u8) -> Grid<bool> {
    sem.map(|&c| c == class)
}

/// Relabels the `bad` pixels by the most frequent label of their good (or already
/// relabelled) 8-neighbours, growing inwards; what stays unreachable becomes wall.
/// Classes that `bad` pixels are not allowed to take in their half (floor above the
/// horizon, ceiling below) are skipped.
pub fn fill_from_neighbours(sem: &mut Grid<u8>, bad: &Grid<bool>) {
    let (h, w) = (sem.height, sem.width);
    let mut todo = bad.clone();
    let mut remaining = todo.count();
    while remaining > 0 {
        let mut changes = Vec::new();
        for i in 0..h {
            for j in 0..w {
                if !*todo.get(i, j) {
                    continue;
                }
                let mut counts = [0u32; NUM_CLASSES];
                for di in -1isize..=1 {
                    for dj in -1isize..=1 {
                        let ii = i as isize + di;
                        if (di == 0 && dj == 0) || ii < 0 || ii >= h as isize {
                            continue;
                        }
                        if *todo.get_wrapped(ii, j as isize + dj) {
                            continue;
                        }
                        let c = *sem.get_wrapped(ii, j as isize + dj) as usize;
                        if c < NUM_CLASSES {
                            counts[c] += 1;
                        }
                    }
                }
                let upper = i < h / 2;
                let was = *sem.get(i, j);
                let mut best: Option<(usize, u32)> = None;
                for (c, &n) in counts.iter().enumerate() {
                    let c8 = c as u8;
                    if n == 0 || c8 == was || (upper && c8 == FLOOR) || (!upper && c8 == CEILING) {
                        continue;
                    }
                    if best.is_none_or(|b| n > b.1) {
                        best = Some((c, n));
                    }
                }
                if let Some((c, _)) = best {
                    changes.push((i, j, c as u8));
                }
            }
        }
        if changes.is_empty() {
            break;
        }
        for (i, j, c) in changes {
            sem.set(i, j, c);
            todo.set(i, j, false);
        }
        remaining = todo.count();
    }
    for k in 0..h * w {
        if todo.data[k] {
            sem.data[k] = WALL;
        }
    }
}
