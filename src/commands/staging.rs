//! `panodecomp eval staging` and `panodecomp bench staging`.
//!
//! `eval staging` renders held-out synthetic scenes (seed 9001) and the same rooms after
//! each edit (pano-synth's edit renderer: new floor material, new sun, inserted mesh), runs
//! the staging applications on an "oracle decomposition" (EVALUATION ONLY: the ground-truth
//! components, semantics, layout, HDR and sun of the synthetic scene stand in for the
//! upstream stages), and compares each result with the re-rendered ground truth by PSNR and
//! SSIM on the whole image. Two baselines put the numbers in context: the unedited input
//! against the edited ground truth, and the input against its own clean render (the camera
//! noise and JPEG floor).
//!
//! `bench staging` times the insertion of two meshes into a 1024x2048 panorama.

use anyhow::{bail, Context};
use pano_core::geometry::report_angles_to_dir;
use pano_core::Image;
use pano_staging::edit::{FloorMaterialEdit, ObjectEdit, SunEdit, UpAxis};
use pano_staging::floor::{floor_material, load_texture, FloorSettings};
use pano_staging::insert::{insert, InsertSettings};
use pano_staging::mesh::Mesh;
use pano_staging::metrics::{psnr, psnr_masked, ssim};
use pano_staging::sun::{sun_change, SunSettings};
use pano_staging::{Decomposition, Scene};
use pano_synth::edit::{clean_rgb, EditSpec, FloorSpec, Occluder};
use pano_synth::{Synth, SynthConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

const HELD_OUT_SEED: u64 = 9001;
const SHARED: &str = "../shared/data";

#[derive(clap::Args)]
pub struct EvalStagingArgs {
    /// Scenes of the held-out split (indices 0..N).
    #[arg(long, default_value_t = 30)]
    count: u64,
    #[arg(long, default_value_t = HELD_OUT_SEED)]
    seed: u64,
    #[arg(long, default_value = "256x512", value_parser = panodecomp::pipeline::parse_size)]
    size: (usize, usize),
    /// The shared data folder (textures, meshes).
    #[arg(long, default_value = SHARED)]
    shared: PathBuf,
    /// Write before/after PNGs of the first N scenes here.
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, default_value_t = 2)]
    pictures: u64,
    /// Write the summary as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Default, Serialize, Clone)]
struct Row {
    scenes: usize,
    psnr: f64,
    ssim: f64,
    /// The unedited input against the edited ground truth.
    psnr_unedited: f64,
    ssim_unedited: f64,
    /// The input against its own clean render (noise + JPEG).
    psnr_noise_floor: f64,
}

#[derive(Default)]
struct Acc {
    n: usize,
    p: f64,
    s: f64,
    pu: f64,
    su: f64,
    pn: f64,
}

impl Acc {
    fn add(&mut self, staged: &Image, gt: &Image, input: &Image, clean: &Image) {
        self.n += 1;
        self.p += psnr(staged, gt);
        self.s += ssim(staged, gt);
        self.pu += psnr(input, gt);
        self.su += ssim(input, gt);
        self.pn += psnr(input, clean);
    }
    fn row(&self) -> Row {
        let n = self.n.max(1) as f64;
        Row {
            scenes: self.n,
            psnr: self.p / n,
            ssim: self.s / n,
            psnr_unedited: self.pu / n,
            ssim_unedited: self.su / n,
            psnr_noise_floor: self.pn / n,
        }
    }
}

#[derive(Serialize)]
struct Summary {
    seed: u64,
    size: String,
    decomposition: &'static str,
    floor_material: Row,
    floor_glossy: Row,
    floor_carpet: Row,
    sun_change: Row,
    insert: Row,
}

/// The oracle decomposition of a synthetic scene (evaluation only).
fn oracle(scene: &pano_synth::Scene) -> Decomposition {
    Decomposition {
        input: scene.rgb.clone(),
        diffuse: scene.diffuse.clone(),
        ambient: scene.ambient.clone(),
        semantic: scene.semantic.clone(),
        layout: scene.layout.clone(),
        hdr: scene.image_hdr.clone(),
        sun: scene
            .sun
            .present
            .then(|| report_angles_to_dir(scene.sun.elevation_deg, scene.sun.azimuth_deg)),
    }
}

/// The edits of scene `k`: a glossy tile floor on even scenes, a matte (carpet-like) wood
/// texture on odd ones; the sun turned by 12 deg and raised or lowered by 8; a cow in front
/// of the camera, at 55% of the way to the wall of the centre column.
fn edits_for(
    k: u64,
    sc: &Scene,
    shared: &Path,
    sun: Option<(f32, f32)>,
) -> (FloorMaterialEdit, Option<SunEdit>, ObjectEdit) {
    let floor = if k.is_multiple_of(2) {
        FloorMaterialEdit {
            albedo_texture: shared.join("textures/tile_grid_light.png"),
            tile_size: 0.5,
            roughness: 0.12,
            specular: 0.04,
        }
    } else {
        FloorMaterialEdit {
            albedo_texture: shared.join("textures/wood_floor_diff_1k.jpg"),
            tile_size: 0.8,
            roughness: 0.3,
            specular: 0.0,
        }
    };
    let sun = sun.map(|(el, az)| {
        let el2 = if el < 45.0 { el + 8.0 } else { el - 8.0 };
        let mut az2 = az + 12.0;
        if az2 > 180.0 {
            az2 -= 360.0;
        }
        SunEdit {
            elevation_deg: el2,
            azimuth_deg: az2,
        }
    });
    let ahead = glam::Vec3A::new(0.0, 1.0, 0.0);
    let dist = sc.room.hit(glam::Vec3A::ZERO, ahead).map_or(2.0, |h| h.t);
    let obj = ObjectEdit {
        mesh: shared.join("models/spot.obj"),
        position: [0.0, 0.55 * dist],
        rotation_deg: 30.0,
        scale: 0.45,
        albedo: [0.6, 0.55, 0.5],
        up_axis: UpAxis::Y,
    };
    (floor, sun, obj)
}

fn write_png(dir: &Path, name: &str, img: &Image) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    pano_core::io::write_png8(&dir.join(name), img).with_context(|| format!("writing {name}"))
}

pub fn eval(a: EvalStagingArgs) -> anyhow::Result<ExitCode> {
    if !a.shared.join("models/spot.obj").exists() {
        bail!(
            "{} has no models/spot.obj and textures: eval staging needs ../shared/data",
            a.shared.display()
        );
    }
    let mut cfg = SynthConfig::new(a.size.0, a.size.1);
    cfg.textures_dir = Some(a.shared.join("textures"));
    let synth = Synth::new(cfg)?;
    let (mut fl, mut fg, mut fc, mut su, mut ins) = (
        Acc::default(),
        Acc::default(),
        Acc::default(),
        Acc::default(),
        Acc::default(),
    );
    let t0 = Instant::now();
    for k in 0..a.count {
        // The edit description is the user's: derived from the scene's own geometry only to
        // put the object on the floor in view.
        let first = synth.render(a.seed, k)?;
        let dec = oracle(&first);
        let sc = dec.scene()?;
        let sun = first
            .sun
            .present
            .then_some((first.sun.elevation_deg, first.sun.azimuth_deg));
        let (floor, sun_edit, obj) = edits_for(k, &sc, &a.shared, sun);
        let tex = load_texture(&floor)?;
        let mesh = Mesh::from_objects(std::slice::from_ref(&obj))?;
        let floor_spec = FloorSpec {
            texture: Arc::new(pano_synth::texture::Texture::load(&floor.albedo_texture)?),
            tile_size: floor.tile_size as f64,
            roughness: floor.roughness as f64,
            specular: floor.specular as f64,
        };
        let mut specs = vec![
            EditSpec {
                floor: Some(floor_spec),
                ..Default::default()
            },
            EditSpec {
                objects: Some(&mesh as &dyn Occluder),
                ..Default::default()
            },
        ];
        if let Some(s) = &sun_edit {
            specs.push(EditSpec {
                sun: Some((s.elevation_deg as f64, s.azimuth_deg as f64)),
                ..Default::default()
            });
        }
        let tg = Instant::now();
        let (scene, gts) = synth.render_edits(a.seed, k, &specs)?;
        let t_gt = tg.elapsed().as_secs_f64();
        let ts = Instant::now();
        let clean = clean_rgb(&scene.image_hdr);
        let gt: Vec<Image> = gts.iter().map(clean_rgb).collect();
        let staged_floor = floor_material(&sc, &floor, &tex, &FloorSettings::default())?;
        fl.add(&staged_floor.rgb, &gt[0], &scene.rgb, &clean);
        if floor.glossy() { &mut fg } else { &mut fc }.add(
            &staged_floor.rgb,
            &gt[0],
            &scene.rgb,
            &clean,
        );
        let staged_ins = insert(&sc, &mesh, &InsertSettings::default())?;
        ins.add(&staged_ins.rgb, &gt[1], &scene.rgb, &clean);
        let mut staged_sun = None;
        if let Some(s) = &sun_edit {
            let r = sun_change(&sc, glam::Vec3A::from(s.dir()), &SunSettings::default())?;
            su.add(&r.rgb, &gt[2], &scene.rgb, &clean);
            staged_sun = Some(r.rgb);
        }
        let t_st = ts.elapsed().as_secs_f64();
        let floor_mask: Vec<bool> = scene
            .semantic
            .data
            .iter()
            .map(|&c| c == pano_core::semantic::FLOOR)
            .collect();
        let rest: Vec<bool> = floor_mask.iter().map(|f| !f).collect();
        eprintln!(
            "  floor-only / rest PSNR: floor_material {:.2} / {:.2}, insert {:.2} / {:.2}",
            psnr_masked(&staged_floor.rgb, &gt[0], &floor_mask),
            psnr_masked(&staged_floor.rgb, &gt[0], &rest),
            psnr_masked(&staged_ins.rgb, &gt[1], &floor_mask),
            psnr_masked(&staged_ins.rgb, &gt[1], &rest),
        );
        eprintln!(
            "{} floor {:.2} dB  insert {:.2} dB  sun {}  (ground truth {t_gt:.1} s, staging {t_st:.1} s, total {:.0} s)",
            scene.id,
            psnr(&staged_floor.rgb, &gt[0]),
            psnr(&staged_ins.rgb, &gt[1]),
            staged_sun
                .as_ref()
                .map_or("-".into(), |s| format!("{:.2} dB", psnr(s, &gt[2]))),
            t0.elapsed().as_secs_f64()
        );
        if let (Some(out), true) = (&a.out, k < a.pictures) {
            let d = out.join(&scene.id);
            write_png(&d, "input.png", &scene.rgb)?;
            write_png(&d, "floor_material_staged.png", &staged_floor.rgb)?;
            write_png(&d, "floor_material_gt.png", &gt[0])?;
            write_png(&d, "insert_staged.png", &staged_ins.rgb)?;
            write_png(&d, "insert_gt.png", &gt[1])?;
            if let Some(s) = &staged_sun {
                write_png(&d, "sun_change_staged.png", s)?;
                write_png(&d, "sun_change_gt.png", &gt[2])?;
            }
            let alb = pano_staging::albedo::albedo(&sc, 1.0 / 16.0);
            write_png(&d, "albedo_input.png", &alb.input_albedo)?;
            write_png(&d, "albedo_ambient.png", &alb.ambient_albedo)?;
            // One sheet: before | staged | re-rendered ground truth, per application.
            use pano_synth::sheet::{panel, tile};
            let ph = 128;
            let mut panels = vec![
                panel(&scene.rgb, ph, "input"),
                panel(&staged_floor.rgb, ph, "floor_material (staged)"),
                panel(&gt[0], ph, "floor: re-rendered truth"),
                panel(&scene.rgb, ph, "input"),
                panel(&staged_ins.rgb, ph, "insert (staged)"),
                panel(&gt[1], ph, "insert: re-rendered truth"),
            ];
            if let Some(s) = &staged_sun {
                panels.push(panel(&scene.rgb, ph, "input"));
                panels.push(panel(s, ph, "sun_change (staged)"));
                panels.push(panel(&gt[2], ph, "sun: re-rendered truth"));
            }
            panels.push(panel(&scene.rgb, ph, "input"));
            panels.push(panel(&alb.input_albedo, ph, "albedo of the input"));
            panels.push(panel(&alb.ambient_albedo, ph, "albedo of the ambient"));
            write_png(&d, "sheet.png", &tile(&panels, 3))?;
        }
    }
    let s = Summary {
        seed: a.seed,
        size: format!("{}x{}", a.size.0, a.size.1),
        decomposition: "oracle (ground-truth components, semantics, layout, HDR, sun)",
        floor_material: fl.row(),
        floor_glossy: fg.row(),
        floor_carpet: fc.row(),
        sun_change: su.row(),
        insert: ins.row(),
    };
    println!("application     scenes  PSNR dB  SSIM    | unedited PSNR  SSIM   | noise floor PSNR");
    for (name, r) in [
        ("floor_material", &s.floor_material),
        ("  glossy tile", &s.floor_glossy),
        ("  matte wood", &s.floor_carpet),
        ("sun_change", &s.sun_change),
        ("insert", &s.insert),
    ] {
        println!(
            "{name:<15} {:>6}  {:>7.2}  {:.4}  | {:>13.2}  {:.4} | {:>8.2}",
            r.scenes, r.psnr, r.ssim, r.psnr_unedited, r.ssim_unedited, r.psnr_noise_floor
        );
    }
    if let Some(j) = &a.json {
        std::fs::write(j, serde_json::to_string_pretty(&s)? + "\n")?;
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub struct BenchStagingArgs {
    /// Panorama size.
    #[arg(long, default_value = "1024x2048", value_parser = panodecomp::pipeline::parse_size)]
    size: (usize, usize),
    #[arg(long, default_value = SHARED)]
    shared: PathBuf,
    #[arg(long, default_value_t = 5)]
    repeats: usize,
}

/// Times the insertion of spot.obj and teapot.obj into a synthetic 1024x2048 scene.
pub fn bench(a: BenchStagingArgs) -> anyhow::Result<ExitCode> {
    let spot = a.shared.join("models/spot.obj");
    let teapot = a.shared.join("models/teapot.obj");
    if !spot.exists() || !teapot.exists() {
        bail!(
            "{} lacks models/spot.obj or models/teapot.obj",
            a.shared.display()
        );
    }
    let mut cfg = SynthConfig::new(a.size.0, a.size.1);
    cfg.supersampling = 1;
    let scene = Synth::new(cfg)?.render(HELD_OUT_SEED, 0)?;
    let sc = oracle(&scene).scene()?;
    let ahead = sc
        .room
        .hit(glam::Vec3A::ZERO, glam::Vec3A::Y)
        .map_or(2.0, |h| h.t);
    let objs = [
        ObjectEdit {
            mesh: spot,
            position: [-0.4, 0.5 * ahead],
            rotation_deg: 30.0,
            scale: 0.45,
            albedo: [0.6, 0.55, 0.5],
            up_axis: UpAxis::Y,
        },
        ObjectEdit {
            mesh: teapot,
            position: [0.5, 0.45 * ahead],
            rotation_deg: -20.0,
            scale: 0.12,
            albedo: [0.7, 0.7, 0.75],
            up_axis: UpAxis::Y,
        },
    ];
    let mut times = Vec::new();
    let mut tris = 0;
    for _ in 0..a.repeats.max(1) {
        let t = Instant::now();
        let mesh = Mesh::from_objects(&objs)?;
        let r = insert(&sc, &mesh, &InsertSettings::default())?;
        times.push(t.elapsed().as_secs_f64());
        tris = mesh.triangle_count();
        std::hint::black_box(r.rgb);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "insert {} triangles into {}x{} ({} threads): median {:.3} s, min {:.3} s over {} runs (OBJ load + BVH + render)",
        tris,
        a.size.0,
        a.size.1,
        rayon::current_num_threads(),
        times[times.len() / 2],
        times[0],
        times.len()
    );
    Ok(ExitCode::SUCCESS)
}
