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
//! With `--predicted PIPELINE` the same edits are also applied to the project's own
//! decomposition of the same camera images (`staging_predicted`: the pipeline file, e.g.
//! `pipelines/stage.yaml`, without its staging stages, run in-process) and scored against the
//! same re-renders: a second, labelled row set with no target. `--breakdown` prints where
//! the floor edit's error lies (`staging_breakdown`).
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
    /// Print where the floor edit's error lies (regions, terms), per scene and on average.
    #[arg(long)]
    breakdown: bool,
    /// Floor: fit the scale of the HDR map's light sources (default: the stage's).
    #[arg(long)]
    fit_sources: Option<bool>,
    /// The applications evaluated (their re-renders are the slow part).
    #[arg(long, value_delimiter = ',', default_value = "floor,insert,sun")]
    apps: Vec<App>,
    /// Also apply the edits to the project's predicted decomposition, made by this pipeline
    /// file without its staging stages (e.g. pipelines/stage.yaml), and report that row.
    #[arg(long)]
    predicted: Option<PathBuf>,
    /// Working folder of the predicted decomposition (cleared first; default: a folder
    /// in the system's temporary directory).
    #[arg(long)]
    work: Option<PathBuf>,
}

/// A staging application of the evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum App {
    Floor,
    Insert,
    Sun,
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
    /// Scenes where the application could not run (scored with the input unchanged, as the
    /// stage leaves it).
    #[serde(skip_serializing_if = "is_zero")]
    not_applied: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

#[derive(Default)]
struct Acc {
    n: usize,
    p: f64,
    s: f64,
    pu: f64,
    su: f64,
    pn: f64,
    not_applied: usize,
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
            not_applied: self.not_applied,
        }
    }
}

/// The rows of one decomposition.
#[derive(Default)]
struct Rows {
    floor: Acc,
    glossy: Acc,
    matte: Acc,
    sun: Acc,
    insert: Acc,
}

#[derive(Serialize)]
struct RowSet {
    decomposition: String,
    floor_material: Row,
    floor_glossy: Row,
    floor_carpet: Row,
    sun_change: Row,
    insert: Row,
}

impl Rows {
    fn set(&self, decomposition: String) -> RowSet {
        RowSet {
            decomposition,
            floor_material: self.floor.row(),
            floor_glossy: self.glossy.row(),
            floor_carpet: self.matte.row(),
            sun_change: self.sun.row(),
            insert: self.insert.row(),
        }
    }
}

#[derive(Serialize)]
struct Summary {
    seed: u64,
    size: String,
    #[serde(flatten)]
    oracle: RowSet,
    /// The same edits on the project's own predicted decomposition (no target).
    #[serde(skip_serializing_if = "Option::is_none")]
    predicted: Option<RowSet>,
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

/// One held-out scene with its edits and their re-rendered ground truth (8-bit, clean).
struct Case {
    id: String,
    rgb: Image,
    clean: Image,
    floor: FloorMaterialEdit,
    tex: Arc<pano_synth::texture::Texture>,
    sun: Option<SunEdit>,
    mesh: Mesh,
    gt_floor: Option<Image>,
    gt_insert: Option<Image>,
    gt_sun: Option<Image>,
}

/// The staged images of one decomposition of a case.
struct Staged {
    floor: Option<pano_staging::floor::FloorResult>,
    insert: Option<Image>,
    sun: Option<Image>,
}

/// Runs the three applications on `dec` (`None`: the decomposition failed) and scores them;
/// an application that cannot run leaves the input unchanged (as its stage does) and is
/// counted as not applied.
fn stage_case(
    c: &Case,
    dec: Option<&Decomposition>,
    fs: &FloorSettings,
    rows: &mut Rows,
) -> Staged {
    let note = |what: &str, e: &dyn std::fmt::Display| eprintln!("{}: {what}: {e}", c.id);
    let sc = dec.and_then(|d| d.scene().map_err(|e| note("decomposition", &e)).ok());
    let floor = sc.as_ref().filter(|_| c.gt_floor.is_some()).and_then(|sc| {
        floor_material(sc, &c.floor, &c.tex, fs)
            .map_err(|e| note("floor_material", &e))
            .ok()
    });
    let insert = sc
        .as_ref()
        .filter(|_| c.gt_insert.is_some())
        .and_then(|sc| {
            insert(sc, &c.mesh, &InsertSettings::default())
                .map_err(|e| note("insert", &e))
                .ok()
                .map(|r| r.rgb)
        });
    let sun = match (&sc, &c.sun, &c.gt_sun) {
        (Some(sc), Some(s), Some(_)) => {
            sun_change(sc, glam::Vec3A::from(s.dir()), &SunSettings::default())
                .map_err(|e| note("sun_change", &e))
                .ok()
                .map(|r| r.rgb)
        }
        _ => None,
    };
    let score = |acc: &mut Acc, staged: Option<&Image>, gt: &Image| {
        acc.add(staged.unwrap_or(&c.rgb), gt, &c.rgb, &c.clean);
        if staged.is_none() {
            acc.not_applied += 1;
        }
    };
    if let Some(gt) = &c.gt_floor {
        let fl = floor.as_ref().map(|f| &f.rgb);
        score(&mut rows.floor, fl, gt);
        let part = if c.floor.glossy() {
            &mut rows.glossy
        } else {
            &mut rows.matte
        };
        score(part, fl, gt);
    }
    if let Some(gt) = &c.gt_insert {
        score(&mut rows.insert, insert.as_ref(), gt);
    }
    if let Some(gt) = &c.gt_sun {
        score(&mut rows.sun, sun.as_ref(), gt);
    }
    Staged { floor, insert, sun }
}

/// One line per scene: each application's PSNR.
fn scene_line(c: &Case, st: &Staged, label: &str) -> String {
    let p = |img: Option<&Image>, gt: &Option<Image>| match (img, gt) {
        (_, None) => "-".to_string(),
        (None, Some(_)) => "not applied".into(),
        (Some(i), Some(g)) => format!("{:.2} dB", psnr(i, g)),
    };
    format!(
        "{} [{label}] floor {}  insert {}  sun {}",
        c.id,
        p(st.floor.as_ref().map(|f| &f.rgb), &c.gt_floor),
        p(st.insert.as_ref(), &c.gt_insert),
        p(st.sun.as_ref(), &c.gt_sun),
    )
}

/// The before / staged / re-rendered sheet and PNGs of one scene.
fn pictures(d: &Path, c: &Case, st: &Staged, dec: &Decomposition) -> anyhow::Result<()> {
    use pano_synth::sheet::{panel, tile};
    write_png(d, "input.png", &c.rgb)?;
    let ph = 128;
    let mut panels = Vec::new();
    let apps: [(&str, Option<&Image>, Option<&Image>); 3] = [
        (
            "floor_material",
            st.floor.as_ref().map(|f| &f.rgb),
            c.gt_floor.as_ref(),
        ),
        ("insert", st.insert.as_ref(), c.gt_insert.as_ref()),
        ("sun_change", st.sun.as_ref(), c.gt_sun.as_ref()),
    ];
    for (name, staged, gt) in apps {
        let (Some(staged), Some(gt)) = (staged, gt) else {
            continue;
        };
        write_png(d, &format!("{name}_staged.png"), staged)?;
        write_png(d, &format!("{name}_gt.png"), gt)?;
        // The error, 4x amplified (mid-grey = none, brighter = staged too bright).
        let err = Image::from_vec(
            gt.height,
            gt.width,
            3,
            staged
                .data
                .iter()
                .zip(&gt.data)
                .map(|(s, g)| (0.5 + 4.0 * (s - g)).clamp(0.0, 1.0))
                .collect(),
        );
        write_png(d, &format!("{name}_error.png"), &err)?;
        panels.push(panel(&c.rgb, ph, "input"));
        panels.push(panel(staged, ph, &format!("{name} (staged)")));
        panels.push(panel(gt, ph, &format!("{name}: re-rendered truth")));
    }
    if let Ok(sc) = dec.scene() {
        let alb = pano_staging::albedo::albedo(&sc, 1.0 / 16.0);
        write_png(d, "albedo_input.png", &alb.input_albedo)?;
        write_png(d, "albedo_ambient.png", &alb.ambient_albedo)?;
        panels.push(panel(&c.rgb, ph, "input"));
        panels.push(panel(&alb.input_albedo, ph, "albedo of the input"));
        panels.push(panel(&alb.ambient_albedo, ph, "albedo of the ambient"));
    }
    write_png(d, "sheet.png", &tile(&panels, 3))
}

fn print_rows(title: &str, rows: &RowSet) {
    println!("{title}: {}", rows.decomposition);
    println!("application     scenes  PSNR dB  SSIM    | unedited PSNR  SSIM   | noise floor PSNR | not applied");
    for (name, r) in [
        ("floor_material", &rows.floor_material),
        ("  glossy tile", &rows.floor_glossy),
        ("  matte wood", &rows.floor_carpet),
        ("sun_change", &rows.sun_change),
        ("insert", &rows.insert),
    ] {
        println!(
            "{name:<15} {:>6}  {:>7.2}  {:.4}  | {:>13.2}  {:.4} | {:>16.2} | {}",
            r.scenes,
            r.psnr,
            r.ssim,
            r.psnr_unedited,
            r.ssim_unedited,
            r.psnr_noise_floor,
            r.not_applied
        );
    }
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
    let mut fs = FloorSettings::default();
    if let Some(v) = a.fit_sources {
        fs.fit_sources = v;
    }
    eprintln!("floor settings: {fs:?}");
    let mut oracle_rows = Rows::default();
    let (mut bd_glossy, mut bd_matte) = (
        super::staging_breakdown::Means::default(),
        super::staging_breakdown::Means::default(),
    );
    let mut cases = Vec::new();
    let mut textures = std::collections::HashMap::new();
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
        let tex = match textures.get(&floor.albedo_texture) {
            Some(t) => Arc::clone(t),
            None => {
                let t = Arc::new(load_texture(&floor)?);
                textures.insert(floor.albedo_texture.clone(), Arc::clone(&t));
                t
            }
        };
        let mesh = Mesh::from_objects(std::slice::from_ref(&obj))?;
        let floor_spec = FloorSpec {
            texture: Arc::clone(&tex),
            tile_size: floor.tile_size as f64,
            roughness: floor.roughness as f64,
            specular: floor.specular as f64,
        };
        // The re-renders asked for, in the order floor, insert, sun.
        let mut specs = Vec::new();
        let mut which = Vec::new();
        if a.apps.contains(&App::Floor) {
            specs.push(EditSpec {
                floor: Some(floor_spec),
                ..Default::default()
            });
            which.push(App::Floor);
        }
        if a.apps.contains(&App::Insert) {
            specs.push(EditSpec {
                objects: Some(&mesh as &dyn Occluder),
                ..Default::default()
            });
            which.push(App::Insert);
        }
        if let (Some(s), true) = (&sun_edit, a.apps.contains(&App::Sun)) {
            specs.push(EditSpec {
                sun: Some((s.elevation_deg as f64, s.azimuth_deg as f64)),
                ..Default::default()
            });
            which.push(App::Sun);
        }
        let tg = Instant::now();
        let (scene, gts) = synth.render_edit_parts(a.seed, k, &specs)?;
        drop(specs);
        let t_gt = tg.elapsed().as_secs_f64();
        let ts = Instant::now();
        let gt_of = |app: App| {
            which
                .iter()
                .position(|w| *w == app)
                .map(|i| clean_rgb(&gts[i].total))
        };
        let case = Case {
            id: scene.id.clone(),
            rgb: scene.rgb.clone(),
            clean: clean_rgb(&scene.image_hdr),
            floor,
            tex,
            sun: sun_edit,
            mesh,
            gt_floor: gt_of(App::Floor),
            gt_insert: gt_of(App::Insert),
            gt_sun: gt_of(App::Sun),
        };
        let floor_parts = which
            .iter()
            .position(|w| *w == App::Floor)
            .and_then(|i| gts[i].parts.as_ref());
        let st = stage_case(&case, Some(&dec), &fs, &mut oracle_rows);
        let t_st = ts.elapsed().as_secs_f64();
        if let (true, Some(parts), Some(staged_floor), Some(gt)) =
            (a.breakdown, floor_parts, &st.floor, &case.gt_floor)
        {
            let f = super::staging_breakdown::floor_breakdown(
                staged_floor,
                &sc,
                gt,
                parts,
                &scene.semantic.data,
            );
            eprintln!(
                "  breakdown {}: {}",
                case.id,
                super::staging_breakdown::line(&f)
            );
            if case.floor.glossy() {
                &mut bd_glossy
            } else {
                &mut bd_matte
            }
            .add(&f);
        }
        if let (Some(staged), Some(gt)) = (&st.floor, &case.gt_floor) {
            let floor_mask: Vec<bool> = scene
                .semantic
                .data
                .iter()
                .map(|&c| c == pano_core::semantic::FLOOR)
                .collect();
            let rest: Vec<bool> = floor_mask.iter().map(|f| !f).collect();
            eprintln!(
                "  floor-only / rest PSNR: floor_material {:.2} / {:.2}",
                psnr_masked(&staged.rgb, gt, &floor_mask),
                psnr_masked(&staged.rgb, gt, &rest),
            );
        }
        eprintln!(
            "{}  (ground truth {t_gt:.1} s, staging {t_st:.1} s, total {:.0} s)",
            scene_line(&case, &st, "oracle"),
            t0.elapsed().as_secs_f64()
        );
        if let (Some(out), true) = (&a.out, k < a.pictures) {
            pictures(&out.join(&case.id), &case, &st, &dec)?;
        }
        cases.push(case);
    }
    if a.breakdown {
        bd_glossy.print("floor_material breakdown, glossy tile (mean over scenes):");
        bd_matte.print("floor_material breakdown, matte wood (mean over scenes):");
    }
    let predicted = match &a.predicted {
        None => None,
        Some(pipeline) => {
            let work = a
                .work
                .clone()
                .unwrap_or_else(|| std::env::temp_dir().join("panodecomp-eval-staging"));
            let inputs: Vec<(String, Image)> = cases
                .iter()
                .map(|c| (c.id.clone(), c.rgb.clone()))
                .collect();
            let decs = super::staging_predicted::predict(pipeline, &inputs, &work)?;
            let mut rows = Rows::default();
            for (k, (c, dec)) in cases.iter().zip(&decs).enumerate() {
                if let Err(e) = dec {
                    eprintln!("{}: no predicted decomposition: {e}", c.id);
                }
                let dec = dec.as_ref().ok();
                let st = stage_case(c, dec, &fs, &mut rows);
                eprintln!("{}", scene_line(c, &st, "predicted"));
                if let (Some(out), Some(dec), true) = (&a.out, dec, (k as u64) < a.pictures) {
                    pictures(&out.join(&c.id).join("predicted"), c, &st, dec)?;
                }
            }
            Some(rows.set(format!(
                "predicted ({} without its staging stages, run on the camera images: hdr, semantic, layout, effects, sun, diffuse, ambient)",
                pipeline.display()
            )))
        }
    };
    let s = Summary {
        seed: a.seed,
        size: format!("{}x{}", a.size.0, a.size.1),
        oracle: oracle_rows
            .set("oracle (ground-truth components, semantics, layout, HDR, sun)".into()),
        predicted,
    };
    print_rows("oracle", &s.oracle);
    if let Some(p) = &s.predicted {
        print_rows("predicted (no target)", p);
    }
    eprintln!("{} scenes in {:.0} s", a.count, t0.elapsed().as_secs_f64());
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
    // Per run: wall seconds, CPU seconds of the process, phases (mesh, then insert's own).
    type Phases = Vec<(&'static str, f64)>;
    let mut runs: Vec<(f64, Option<f64>, Phases)> = Vec::new();
    let mut tris = 0;
    for _ in 0..a.repeats.max(1) {
        let cpu0 = super::synth::cpu_seconds();
        let t = Instant::now();
        let mesh = Mesh::from_objects(&objs)?;
        let t_mesh = t.elapsed().as_secs_f64();
        let r = insert(&sc, &mesh, &InsertSettings::default())?;
        let wall = t.elapsed().as_secs_f64();
        let cpu = cpu0.zip(super::synth::cpu_seconds()).map(|(a, b)| b - a);
        let mut phases = vec![("OBJ load + BVH", t_mesh)];
        phases.extend(r.phases);
        runs.push((wall, cpu, phases));
        tris = mesh.triangle_count();
        std::hint::black_box(r.rgb);
    }
    runs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (wall, cpu, phases) = &runs[runs.len() / 2];
    println!(
        "insert {} triangles into {}x{} ({} threads): median {:.3} s, min {:.3} s over {} runs (OBJ load + BVH + render); CPU time of the median run {}",
        tris,
        a.size.0,
        a.size.1,
        rayon::current_num_threads(),
        wall,
        runs[0].0,
        runs.len(),
        cpu.map_or("unknown".to_string(), |c| format!("{c:.3} s")),
    );
    for (name, secs) in phases {
        println!("  {name:<18} {secs:>7.3} s");
    }
    Ok(ExitCode::SUCCESS)
}
