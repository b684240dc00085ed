//! Before/after sheet of one item written by `pipelines/stage.yaml`: the input, then each
//! staged image found under `staged/` (floor_material, sun_change, insert, albedo), in rows
//! of three. Usage: `cargo run --release -p pano-staging --example staging_sheet -- ITEM_DIR
//! OUT.png` (the docs/ pictures of real panoramas were made so).

use pano_core::io::{read_image, write_png8, ReadOptions};
use pano_synth::sheet::{panel, tile};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(dir), Some(out)) = (args.get(1), args.get(2)) else {
        return Err("usage: staging_sheet ITEM_DIR OUT.png".into());
    };
    let dir = PathBuf::from(dir);
    let read = |p: PathBuf| read_image(&p, &ReadOptions::default()).map(|d| d.image);
    let input = read(dir.join("rgb.png"))?;
    let ph = 160;
    let mut panels = Vec::new();
    for name in ["floor_material", "sun_change", "insert", "albedo"] {
        let p = dir.join("staged").join(name).join("rgb.png");
        if p.exists() {
            panels.push(panel(&input, ph, "input"));
            panels.push(panel(&read(p)?, ph, &format!("{name} (staged)")));
        }
    }
    write_png8(&PathBuf::from(out), &tile(&panels, 2))?;
    Ok(())
}
