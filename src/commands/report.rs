//! `panodecomp report OUT --out REPORT_DIR`: a static HTML report of a job's output folder.
//! Per panorama: an interactive 360-degree viewer (Pannellum 2.5.7, MIT, vendored in
//! `src/report/vendor/` and written into the report, so it opens with no network) with a
//! switch between the layers that are present (input, spec, sunlight, diffuse, ambient,
//! staged edits, the semantic overlay) and the sun direction drawn as a marker. For the
//! job: per-stage latency table and bar plot, and the failed items with their reasons, read
//! from the state folder's ledger through the same code as `status --json`.

use crate::commands::run::{job_json, open_existing, DEFAULT_STATE};
use anyhow::Context;
use pano_core::io::{self, ReadOptions};
use pano_core::{semantic, Image};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const PANNELLUM_JS: &str = include_str!("../report/vendor/pannellum.js");
const PANNELLUM_CSS: &str = include_str!("../report/vendor/pannellum.css");
const PANNELLUM_LICENSE: &str = include_str!("../report/vendor/PANNELLUM-LICENSE");

#[derive(clap::Args)]
pub struct ReportArgs {
    /// A job's output folder (one folder per panorama).
    pub out_dir: PathBuf,
    /// Where to write the report.
    #[arg(long = "out")]
    pub report: PathBuf,
    /// State folder with the job's ledger (latencies, failures); skipped when absent.
    #[arg(long, default_value = DEFAULT_STATE)]
    pub state: PathBuf,
    /// The job (default: the most recently updated job of the state folder).
    #[arg(long)]
    pub job: Option<String>,
}

/// The layers of a panorama folder, in switch order: (button label, file).
const LAYERS: [(&str, &str); 5] = [
    ("input", "rgb.png"),
    ("spec", "spec.png"),
    ("sunlight", "sunlight.png"),
    ("diffuse", "diffuse.png"),
    ("ambient", "ambient.png"),
];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A plain name usable in a file name and an element id.
fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// One panorama's layers: (label, file name in the report folder).
struct Item {
    id: String,
    layers: Vec<(String, String)>,
    sun: Option<(f32, f32)>,
}

/// The input blended with the semantic colours.
fn overlay(input: &Image, sem: &pano_core::Grid<u8>) -> Option<Image> {
    if input.height != sem.height || input.width != sem.width || input.channels != 3 {
        return None;
    }
    let col = semantic::colorize(sem);
    let data = input
        .data
        .iter()
        .zip(&col.data)
        .map(|(a, b)| 0.5 * a + 0.5 * b)
        .collect();
    Some(Image::from_vec(input.height, input.width, 3, data))
}

fn collect_item(src: &Path, dst: &Path, id: &str) -> anyhow::Result<Option<Item>> {
    let mut layers = Vec::new();
    std::fs::create_dir_all(dst)?;
    for (label, file) in LAYERS {
        let p = src.join(file);
        if p.is_file() {
            std::fs::copy(&p, dst.join(file))
                .with_context(|| format!("copying {}", p.display()))?;
            layers.push((label.to_string(), file.to_string()));
        }
    }
    // Staged edits: staged/NAME/rgb.png.
    if let Ok(rd) = std::fs::read_dir(src.join("staged")) {
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("rgb.png").is_file())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        for n in names {
            let file = format!("staged_{}.png", slug(&n));
            std::fs::copy(src.join("staged").join(&n).join("rgb.png"), dst.join(&file))?;
            layers.push((format!("staged: {n}"), file));
        }
    }
    if layers.is_empty() {
        return Ok(None);
    }
    // Semantic overlay on the input.
    if let (true, Ok(sem)) = (
        src.join("rgb.png").is_file(),
        io::read_gray8(&src.join("semantic.png")),
    ) {
        let input = io::read_image(&src.join("rgb.png"), &ReadOptions::any_aspect())?;
        if let Some(o) = overlay(&input.image, &sem) {
            io::write_png8(&dst.join("semantic_overlay.png"), &o)?;
            layers.push(("semantic".into(), "semantic_overlay.png".into()));
        }
    }
    let sun = std::fs::read(src.join("sun.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| {
            if v["present"].as_bool() != Some(true) {
                return None;
            }
            Some((
                v["elevation_deg"].as_f64()? as f32,
                v["azimuth_deg"].as_f64()? as f32,
            ))
        });
    Ok(Some(Item {
        id: id.to_string(),
        layers,
        sun,
    }))
}

fn item_page(it: &Item) -> String {
    let scenes: Vec<String> = it
        .layers
        .iter()
        .map(|(label, file)| {
            let hot = match it.sun {
                Some((el, az)) => format!(
                    r#",hotSpots:[{{pitch:{el},yaw:{az},cssClass:"sun-marker",createTooltipFunc:sunTip,createTooltipArgs:"sun: elevation {el:.1}°, azimuth {az:.1}°"}}]"#
                ),
                None => String::new(),
            };
            format!(
                r#"{:?}:{{type:"equirectangular",panorama:{:?},title:{:?}{hot}}}"#,
                slug(label),
                file,
                format!("{} — {}", it.id, label)
            )
        })
        .collect();
    let buttons: String = it
        .layers
        .iter()
        .map(|(label, _)| {
            format!(
                r#"<button id="layer-{0}" onclick="show('{0}')">{1}</button> "#,
                slug(label),
                esc(label)
            )
        })
        .collect();
    let sun_line = match it.sun {
        Some((el, az)) => format!("Sun (marker ☀): elevation {el:.1}°, azimuth {az:.1}°."),
        None => "No sun detected.".into(),
    };
    let first = slug(&it.layers[0].0);
    format!(
        r#"<!doctype html><html><head><meta charset="utf-8"><title>{id}</title>
<link rel="icon" href="data:,"><link rel="stylesheet" href="vendor/pannellum.css"><script src="vendor/pannellum.js"></script>
<style>body{{font-family:sans-serif;margin:1em}}#pano{{width:100%;height:520px}}
.sun-marker{{width:26px;height:26px;border-radius:50%;background:#ffd700;border:3px solid #ff8c00;box-shadow:0 0 12px #ffd700}}
button.active{{background:#335;color:#fff}}</style></head><body>
<p><a href="index.html">← report</a></p><h1>{id}</h1><p>{sun_line}</p>
<div id="switch">{buttons}</div><div id="pano"></div>
<script>
function sunTip(div, text) {{ div.title = text; }}
var viewer = pannellum.viewer('pano', {{default:{{firstScene:{first:?},autoLoad:true,sceneFadeDuration:0,compass:false,hfov:110}},scenes:{{{scenes}}}}});
function show(name) {{
  viewer.loadScene(name, 'same', 'same', 'same');
  document.querySelectorAll('#switch button').forEach(function(b) {{ b.classList.toggle('active', b.id === 'layer-' + name); }});
}}
document.getElementById('layer-' + {first:?}).classList.add('active');
</script></body></html>
"#,
        id = esc(&it.id),
        scenes = scenes.join(",")
    )
}

/// Per-stage latency statistics and failures of a job (`status --json` form).
fn job_section(job: &serde_json::Value) -> String {
    use std::collections::BTreeMap;
    let mut lat: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut cached: BTreeMap<String, usize> = BTreeMap::new();
    for it in job["items"].as_array().into_iter().flatten() {
        for st in it["stages"].as_array().into_iter().flatten() {
            let name = st["stage"].as_str().unwrap_or("?").to_string();
            if st["cached"].as_bool() == Some(true) {
                *cached.entry(name.clone()).or_default() += 1;
            }
            if let Some(ms) = st["ms"].as_f64() {
                lat.entry(name).or_default().push(ms);
            }
        }
    }
    let mut h = String::new();
    let _ = write!(
        h,
        "<h2>Job {}</h2><p>state {}, {} items done, {} failed.</p>",
        esc(job["id"].as_str().unwrap_or("?")),
        esc(&job["state"].to_string()),
        job["done"],
        job["failed"]
    );
    h.push_str("<table border=1 cellpadding=4><tr><th>stage</th><th>runs</th><th>cached</th><th>mean ms</th><th>median ms</th><th>p95 ms</th><th>max ms</th></tr>");
    let mut means = Vec::new();
    for (stage, v) in &mut lat {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n.max(1) as f64;
        let q = |f: f64| v[((n as f64 - 1.0) * f).round() as usize];
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{n}</td><td>{}</td><td>{mean:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td></tr>",
            esc(stage),
            cached.get(stage).copied().unwrap_or(0),
            q(0.5),
            q(0.95),
            v[n - 1]
        );
        means.push((stage.clone(), mean));
    }
    h.push_str("</table>");
    // Bar plot of the mean latency per stage.
    let maxm = means.iter().map(|m| m.1).fold(1e-9, f64::max);
    let bh = 22;
    let _ = write!(
        h,
        r#"<h3>Mean latency per stage</h3><svg id="latency-plot" width="640" height="{}" xmlns="http://www.w3.org/2000/svg">"#,
        means.len() * bh + 10
    );
    for (k, (stage, m)) in means.iter().enumerate() {
        let w = 440.0 * m / maxm;
        let y = k * bh + 5;
        let _ = write!(
            h,
            r##"<text x="0" y="{}" font-size="13">{}</text><rect x="130" y="{y}" width="{w:.1}" height="{}" fill="#4a78c2"/><text x="{:.1}" y="{}" font-size="12">{m:.1} ms</text>"##,
            y + 15,
            esc(stage),
            bh - 6,
            135.0 + w,
            y + 15
        );
    }
    h.push_str("</svg><h3>Failures</h3>");
    let dead = job["dead_letters"].as_array().cloned().unwrap_or_default();
    if dead.is_empty() {
        h.push_str("<p>None.</p>");
    } else {
        h.push_str("<table border=1 cellpadding=4><tr><th>item</th><th>stage</th><th>attempts</th><th>reason</th></tr>");
        for d in dead {
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(d["item"].as_str().unwrap_or("?")),
                esc(d["stage"].as_str().unwrap_or("?")),
                d["attempts"],
                esc(d["error"].as_str().unwrap_or(""))
            );
        }
        h.push_str("</table>");
    }
    h
}

pub fn run(a: ReportArgs) -> anyhow::Result<ExitCode> {
    let rd = std::fs::read_dir(&a.out_dir)
        .with_context(|| format!("reading {}", a.out_dir.display()))?;
    let mut dirs: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let vendor = a.report.join("vendor");
    std::fs::create_dir_all(&vendor)?;
    std::fs::write(vendor.join("pannellum.js"), PANNELLUM_JS)?;
    std::fs::write(vendor.join("pannellum.css"), PANNELLUM_CSS)?;
    std::fs::write(vendor.join("PANNELLUM-LICENSE"), PANNELLUM_LICENSE)?;
    let mut items = Vec::new();
    for d in &dirs {
        let id = d
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let dst = a.report.join("items").join(slug(&id));
        if let Some(mut it) = collect_item(d, &dst, &id)? {
            for l in &mut it.layers {
                l.1 = format!("items/{}/{}", slug(&id), l.1);
            }
            std::fs::write(
                a.report.join(format!("item_{}.html", slug(&id))),
                item_page(&it),
            )?;
            items.push(it);
        }
    }
    let mut index = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>panodecomp report</title><link rel=\"icon\" href=\"data:,\">\
<style>body{font-family:sans-serif;margin:1em} img{width:256px;margin:2px}</style></head><body><h1>panodecomp report</h1>",
    );
    let _ = write!(
        index,
        "<p>Output folder: {}</p><h2>Panoramas ({})</h2><ul>",
        esc(&a.out_dir.display().to_string()),
        items.len()
    );
    for it in &items {
        let _ = write!(
            index,
            r#"<li><a href="item_{0}.html"><img src="{1}" alt="{2}"><br>{2}</a> — {3}</li>"#,
            slug(&it.id),
            it.layers[0].1,
            esc(&it.id),
            esc(&it
                .layers
                .iter()
                .map(|l| l.0.as_str())
                .collect::<Vec<_>>()
                .join(", "))
        );
    }
    index.push_str("</ul>");
    match open_state(&a)? {
        Some(job) => index.push_str(&job_section(&job)),
        None => index.push_str("<p>No job ledger (state folder absent or without jobs).</p>"),
    }
    index.push_str("<p>Viewer: Pannellum 2.5.7 (MIT), vendored.</p></body></html>\n");
    std::fs::write(a.report.join("index.html"), index)?;
    println!(
        "report of {} panoramas in {}",
        items.len(),
        a.report.join("index.html").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The chosen job's `status --json` value, if the state folder has one.
fn open_state(a: &ReportArgs) -> anyhow::Result<Option<serde_json::Value>> {
    if !a.state.join("db").exists() {
        return Ok(None);
    }
    let Some(store) = open_existing(&a.state)? else {
        return Ok(None);
    };
    let mut jobs: Vec<panodecomp::job::JobRecord> = store.jobs()?;
    jobs.sort_by_key(|j| j.updated_ms);
    let job = match &a.job {
        Some(id) => jobs.into_iter().find(|j| &j.id == id),
        None => jobs.pop(),
    };
    match job {
        Some(j) => Ok(Some(job_json(&store, &j)?)),
        None => Ok(None),
    }
}
