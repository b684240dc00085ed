//! `panodecomp report` in a real browser: headless Chromium driven through chromedriver's
//! WebDriver HTTP API loads a report of a rendered synthetic scene from a local server; the
//! 360-degree viewer must render (its screenshot is not blank), change when the component
//! switch is clicked, and leave no error in the console. Skips with a message when
//! `chromium` or `chromedriver` is not installed (Debian packages `chromium`,
//! `chromium-driver`).

use pano_core::io::{decode_image, ReadOptions};
use pano_core::Image;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn on_path(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(name))
            .find(|f| f.is_file())
    })
}

/// A minimal static file server for the report folder.
fn serve(root: PathBuf) -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind");
    let port = l.local_addr().expect("addr").port();
    std::thread::spawn(move || {
        for s in l.incoming().flatten() {
            let root = root.clone();
            std::thread::spawn(move || handle(s, &root));
        }
    });
    port
}

fn handle(mut s: TcpStream, root: &Path) {
    let mut line = String::new();
    let mut r = BufReader::new(s.try_clone().expect("clone"));
    if r.read_line(&mut line).is_err() {
        return;
    }
    loop {
        let mut h = String::new();
        if r.read_line(&mut h).map_or(true, |n| n == 0) || h == "\r\n" {
            break;
        }
    }
    let path = line.split_whitespace().nth(1).unwrap_or("/");
    let rel = path.trim_start_matches('/').split('?').next().unwrap_or("");
    let file = root.join(if rel.is_empty() { "index.html" } else { rel });
    let ok = !rel.contains("..") && file.is_file();
    let body = if ok {
        std::fs::read(&file).unwrap_or_default()
    } else {
        b"not found".to_vec()
    };
    let ctype = match file.extension().and_then(|e| e.to_str()) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "application/javascript",
        Some("css") => "text/css",
        Some("png") => "image/png",
        _ => "application/octet-stream",
    };
    let status = if ok { "200 OK" } else { "404 Not Found" };
    let _ = write!(
        s,
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let _ = s.write_all(&body);
}

struct Driver {
    child: Child,
    base: String,
    session: String,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = ureq::delete(&format!("{}/session/{}", self.base, self.session)).call();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn post(url: &str, body: Value) -> Value {
    let r = ureq::post(url)
        .send_json(body)
        .unwrap_or_else(|e| panic!("POST {url}: {e}"));
    r.into_json().expect("json")
}

fn get(url: &str) -> Value {
    ureq::get(url)
        .call()
        .unwrap_or_else(|e| panic!("GET {url}: {e}"))
        .into_json()
        .expect("json")
}

impl Driver {
    fn start(chromium: &Path, chromedriver: &Path, profile: &Path) -> Driver {
        let port = TcpListener::bind("127.0.0.1:0")
            .expect("port")
            .local_addr()
            .expect("addr")
            .port();
        let child = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let base = format!("http://127.0.0.1:{port}");
        let t = Instant::now();
        while ureq::get(&format!("{base}/status")).call().is_err() {
            assert!(
                t.elapsed() < Duration::from_secs(20),
                "chromedriver did not come up"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium.display().to_string(), "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--enable-unsafe-swiftshader", "--window-size=900,800",
                format!("--user-data-dir={}", profile.display())]},
            "goog:loggingPrefs": {"browser": "ALL"}}}});
        let v = post(&format!("{base}/session"), caps);
        let session = v["value"]["sessionId"]
            .as_str()
            .expect("session id")
            .to_string();
        Driver {
            child,
            base,
            session,
        }
    }
    fn url(&self, tail: &str) -> String {
        format!("{}/session/{}/{tail}", self.base, self.session)
    }
    fn js(&self, script: &str) -> Value {
        post(
            &self.url("execute/sync"),
            json!({"script": script, "args": []}),
        )["value"]
            .clone()
    }
    fn element(&self, css: &str) -> String {
        let v = post(
            &self.url("element"),
            json!({"using": "css selector", "value": css}),
        );
        v["value"]
            .as_object()
            .and_then(|o| o.values().next())
            .and_then(|x| x.as_str())
            .unwrap_or_else(|| panic!("no element {css}: {v}"))
            .to_string()
    }
    fn shot(&self, element: &str) -> Image {
        let v = get(&self.url(&format!("element/{element}/screenshot")));
        let png = base64(v["value"].as_str().expect("screenshot"));
        decode_image(&png, "screenshot", &ReadOptions::any_aspect())
            .expect("screenshot decodes")
            .image
    }
    fn wait_loaded(&self) {
        let t = Instant::now();
        while self.js("return typeof viewer !== 'undefined' && viewer.isLoaded() === true;")
            != json!(true)
        {
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "the viewer did not load"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Standard base64 (the WebDriver screenshot encoding).
fn base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let v: Vec<u8> = s.bytes().filter_map(val).collect();
    let mut out = Vec::with_capacity(v.len() * 3 / 4);
    for c in v.chunks(4) {
        let n = c.iter().fold(0u32, |a, &x| (a << 6) | x as u32) << (6 * (4 - c.len()));
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..c.len().saturating_sub(1)]);
    }
    out
}

fn std_dev(img: &Image) -> f64 {
    let n = img.data.len().max(1) as f64;
    let m = img.data.iter().map(|&v| v as f64).sum::<f64>() / n;
    (img.data
        .iter()
        .map(|&v| (v as f64 - m).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

fn mean_abs_diff(a: &Image, b: &Image) -> f64 {
    a.data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum::<f64>()
        / a.data.len().max(1) as f64
}

#[test]
fn report_viewer_renders_switches_and_logs_no_errors() {
    let (Some(chromium), Some(chromedriver)) = (on_path("chromium"), on_path("chromedriver"))
    else {
        eprintln!(
            "SKIPPED report_browser: `chromium` and `chromedriver` are not installed \
             (apt-get install -y chromium chromium-driver)"
        );
        return;
    };
    let exe = env!("CARGO_BIN_EXE_panodecomp");
    let tmp = std::env::temp_dir().join(format!("panodecomp-report-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let out = tmp.join("out");
    let st = Command::new(exe)
        .args([
            "synth", "--count", "1", "--seed", "9001", "--size", "64x128", "--out",
        ])
        .arg(&out)
        .status()
        .expect("synth runs");
    assert!(st.success());
    let report = tmp.join("report");
    let st = Command::new(exe)
        .arg("report")
        .arg(&out)
        .arg("--out")
        .arg(&report)
        .arg("--state")
        .arg(tmp.join("no-state"))
        .status()
        .expect("report runs");
    assert!(st.success());
    let page = std::fs::read_dir(&report)
        .expect("report folder")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .find(|n| n.starts_with("item_"))
        .expect("an item page");
    let port = serve(report.clone());
    let drv = Driver::start(&chromium, &chromedriver, &tmp.join("profile"));
    post(
        &drv.url("url"),
        json!({"url": format!("http://127.0.0.1:{port}/{page}")}),
    );
    drv.wait_loaded();
    let pano = drv.element("#pano");
    let first = drv.shot(&pano);
    assert!(
        first.width > 100 && first.height > 100,
        "viewer {}x{}",
        first.width,
        first.height
    );
    assert!(
        std_dev(&first) > 0.02,
        "the viewer screenshot is blank (std {})",
        std_dev(&first)
    );
    assert_eq!(drv.js("return viewer.getScene();"), json!("input"));
    let button = drv.element("#layer-spec");
    post(&drv.url(&format!("element/{button}/click")), json!({}));
    drv.wait_loaded();
    assert_eq!(drv.js("return viewer.getScene();"), json!("spec"));
    let second = drv.shot(&pano);
    let d = mean_abs_diff(&first, &second);
    assert!(
        d > 0.03,
        "the view did not change after the switch (mean difference {d})"
    );
    let logs = post(&drv.url("se/log"), json!({"type": "browser"}));
    let errors: Vec<&Value> = logs["value"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|e| e["level"] == "SEVERE")
        .collect();
    assert!(errors.is_empty(), "console errors: {errors:?}");
    drop(drv);
    let _ = std::fs::remove_dir_all(&tmp);
}
