//! The floor and sun edits of `pipelines/stage.yaml` applied to one decomposed item folder
//! (`rgb.png`, `semantic.png`, `layout.json`, `sun.json`, `diffuse.png`, `ambient.png`,
//! `hdr.exr`, as a run of the pipeline with every stage in its sink writes them), with
//! settings given on the command line, for looking at what a setting does on a real
//! panorama. Usage: `cargo run --release -p pano-staging --example stage_dir -- ITEM_DIR
//! OUT_DIR TEXTURE [fit_sources=1] [min_ratio=0.3] [one_colour=1]`.

use pano_core::geometry::report_angles_to_dir;
use pano_core::io::{read_gray8, read_image, write_png8, ReadOptions};
use pano_staging::edit::FloorMaterialEdit;
use pano_staging::floor::{floor_material, load_texture, FloorSettings};
use pano_staging::sun::{sun_change, SunSettings};
use pano_staging::Decomposition;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(dir), Some(out), Some(tex)) = (args.get(1), args.get(2), args.get(3)) else {
        return Err("usage: stage_dir ITEM_DIR OUT_DIR TEXTURE [key=value]...".into());
    };
    let dir = PathBuf::from(dir);
    let out = PathBuf::from(out);
    std::fs::create_dir_all(&out)?;
    let img = |n: &str| read_image(&dir.join(n), &ReadOptions::default()).map(|d| d.image);
    let json = |n: &str| -> Result<serde_json::Value, Box<dyn std::error::Error>> {
        Ok(serde_json::from_slice(&std::fs::read(dir.join(n))?)?)
    };
    let sun = json("sun.json")?;
    let dec = Decomposition {
        input: img("rgb.png")?,
        diffuse: img("diffuse.png")?,
        ambient: img("ambient.png")?,
        semantic: read_gray8(&dir.join("semantic.png"))?,
        layout: serde_json::from_value(json("layout.json")?)?,
        hdr: img("hdr.exr")?,
        sun: match (
            sun["present"].as_bool(),
            sun["elevation_deg"].as_f64(),
            sun["azimuth_deg"].as_f64(),
        ) {
            (Some(true), Some(e), Some(a)) => Some(report_angles_to_dir(e as f32, a as f32)),
            _ => None,
        },
    };
    let mut fs = FloorSettings::default();
    let mut ss = SunSettings::default();
    for kv in &args[4..] {
        let (k, v) = kv.split_once('=').ok_or("settings are key=value")?;
        match k {
            "fit_sources" => fs.fit_sources = v == "1",
            "min_ratio" => ss.min_ratio = v.parse()?,
            "one_colour" => ss.one_colour = v == "1",
            _ => return Err(format!("unknown setting {k}").into()),
        }
    }
    let sc = dec.scene()?;
    let edit = FloorMaterialEdit {
        albedo_texture: PathBuf::from(tex),
        tile_size: 0.8,
        roughness: 0.15,
        specular: 0.04,
    };
    let r = floor_material(&sc, &edit, &load_texture(&edit)?, &fs)?;
    println!(
        "floor: source scale {:.3}, input floor albedo {:?}, sun scale {:.3}",
        r.source_scale, r.albedo_in, r.sun_scale
    );
    write_png8(&out.join("floor_material.png"), &r.rgb)?;
    match sun_change(&sc, report_angles_to_dir(35.0, 60.0).into(), &ss) {
        Ok(s) => {
            println!("sun: {} sunlit pixels", s.sunlit_pixels);
            write_png8(&out.join("sun_change.png"), &s.rgb)?;
        }
        Err(e) => println!("sun: {e}"),
    }
    Ok(())
}
