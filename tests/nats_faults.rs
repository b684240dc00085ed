//! The NATS backend against a real nats-server the tests start themselves: credentials
//! (user/password and nkey), outputs byte-identical to `run`, kill -9 of a worker mid-job,
//! nats-server restarts mid-job, a poison item that kills its workers, two pools on one
//! server, and the pool's caps.

mod common;

use common::nats::{available, run_in_process, Cluster};
use common::{tmpdir, tree, write_panoramas};
use std::path::Path;
use std::time::Duration;

const LONG: Duration = Duration::from_secs(240);

/// A pipeline of real stages (decode, two previews) over `input`, retrying twice.
fn pipeline(path: &Path, input: &Path, out: &Path) {
    pipeline_sized(path, input, out, 128);
}

/// [`pipeline`] at working height `h`.
fn pipeline_sized(path: &Path, input: &Path, out: &Path, h: usize) {
    let yaml = format!(
        "name: nats-it\nsource:\n  dir: {}\n  size: {h}x{}\nretry: {{ max_attempts: 2, backoff_ms: 10 }}\nstages:\n  - id: preview\n    kind: preview\n    params: {{ width: 96 }}\n  - id: overlay\n    kind: preview\n    params: {{ width: 64, semantic_overlay: 0.5, file: overlay.jpg }}\nsink:\n  dir: {}\n",
        input.display(),
        2 * h,
        out.display()
    );
    std::fs::write(path, yaml).expect("pipeline");
}

fn count(s: &serde_json::Value, k: &str) -> u64 {
    s[k].as_u64().unwrap_or(u64::MAX)
}

#[test]
fn clients_without_credentials_are_refused() {
    if !available() {
        return;
    }
    let dir = tmpdir("nats-creds");
    let c = Cluster::start(&dir);
    let rt = tokio::runtime::Runtime::new().expect("rt");
    use panodecomp::distributed::{connect, Credentials};
    let none = rt.block_on(connect(&c.server.url(), None, "t"));
    assert!(
        none.is_err(),
        "a client without credentials must be refused"
    );
    let wrong = Credentials::UserPassword {
        user: "panodecomp".into(),
        password: "wrong".into(),
    };
    assert!(rt
        .block_on(connect(&c.server.url(), Some(&wrong), "t"))
        .is_err());
    let good = Credentials::from_file(&c.server.creds).expect("creds file");
    assert!(rt
        .block_on(connect(&c.server.url(), Some(&good), "t"))
        .is_ok());
    // The CLI refuses the same way.
    let o = std::process::Command::new(common::bin())
        .args(["status", "--nats", &c.server.url()])
        .output()
        .expect("status");
    assert_refused(&o);
}

/// A CLI call that the server refused for its credentials.
fn assert_refused(o: &std::process::Output) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "accepted: {err}");
    assert!(err.contains("uthoriz"), "{err}");
}

#[test]
fn nkey_credentials_from_a_file_are_accepted_and_a_wrong_seed_is_refused() {
    if !available() {
        return;
    }
    use panodecomp::distributed::server::{Auth, LocalServer};
    use panodecomp::distributed::{connect, Credentials};
    let dir = tmpdir("nats-nkey");
    let server = LocalServer::start_with(&dir.join("nats"), Auth::NKey).expect("nats-server");
    let rt = tokio::runtime::Runtime::new().expect("rt");
    let good = Credentials::from_file(&server.creds).expect("creds file");
    assert!(
        matches!(&good, Credentials::NKey { seed } if seed.starts_with("SU")),
        "the file holds an nkey user seed: {good:?}"
    );
    let url = server.url();
    assert!(rt.block_on(connect(&url, Some(&good), "t")).is_ok());
    assert!(
        rt.block_on(connect(&url, None, "t")).is_err(),
        "a client without credentials must be refused"
    );
    let other = nkeys::KeyPair::new_user().seed().expect("seed");
    let wrong = Credentials::NKey {
        seed: other.clone(),
    };
    assert!(
        rt.block_on(connect(&url, Some(&wrong), "t")).is_err(),
        "another user's seed must be refused"
    );
    // The CLI reads the seed file: let in (the job is unknown: exit 2), or refused.
    let status = |creds: &Path| {
        std::process::Command::new(common::bin())
            .args(["status", "no-such-job", "--nats", &url, "--creds"])
            .arg(creds)
            .output()
            .expect("status")
    };
    let o = status(&server.creds);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let wrong_file = dir.join("wrong.creds");
    std::fs::write(&wrong_file, format!("{other}\n")).expect("write");
    let o = status(&wrong_file);
    assert_refused(&o);
}

#[test]
fn kill_9_of_a_worker_mid_job_loses_nothing_and_matches_run() {
    if !available() {
        return;
    }
    let dir = tmpdir("nats-kill");
    let input = dir.join("in");
    // Enough items that the kill lands mid-job on a quiet machine too: there, two workers
    // finish 48 of these previews before the first status poll sees 4 of them done.
    const N: u64 = 240;
    write_panoramas(&input, N as usize, 128);
    let yaml = dir.join("p.yaml");
    pipeline(&yaml, &input, &dir.join("unused"));
    run_in_process(&yaml, &input, &dir.join("out-run"), &dir.join("state-run"));

    let mut c = Cluster::start(&dir);
    c.pool("pk");
    let w1 = c.worker("pk", "w1", &[]);
    c.worker("pk", "w2", &[]);
    let out = dir.join("out-nats");
    let job = c.submit("pk", &yaml, &input, &out);
    let s = c.wait_for("pk", &job, LONG, |s| count(s, "done") >= 4);
    assert_eq!(s["state"], "running", "the kill must come mid-job: {s:#}");
    c.kill(w1);
    c.worker("pk", "w3", &[]);
    let s = c.wait_end("pk", &job, LONG);
    assert_eq!(s["state"], "done", "{s:#}\n{}", c.logs());
    assert_eq!(count(&s, "done"), N, "each item counted once: {s:#}");
    assert_eq!(count(&s, "failed"), 0);
    assert_eq!(count(&s, "settled"), N);
    assert_eq!(count(&s, "fed"), N);
    let (a, b) = (tree(&dir.join("out-run")), tree(&out));
    assert_eq!(
        a.len(),
        N as usize * 3,
        "decode has no files; two previews and rgb per item"
    );
    assert!(
        a == b,
        "NATS outputs differ from `run`: {}",
        differences(&a, &b)
    );

    // Submitting the finished job again touches nothing: every item is skipped.
    let again = c.submit("pk", &yaml, &input, &out);
    assert_eq!(again, job, "the same pipeline is the same job");
    let s = c.wait_end("pk", &job, LONG);
    assert_eq!(count(&s, "skipped"), N, "{s:#}");
    assert_eq!(count(&s, "done"), N, "{s:#}");
}

#[test]
fn restarting_nats_server_mid_job_finishes_the_job() {
    if !available() {
        return;
    }
    // Enough items that the job outlasts the first restart (session 5's backend finishes
    // 40 of these in about a second).
    const N: u64 = 120;
    let dir = tmpdir("nats-restart");
    let input = dir.join("in");
    write_panoramas(&input, N as usize, 128);
    let yaml = dir.join("p.yaml");
    pipeline(&yaml, &input, &dir.join("unused"));
    run_in_process(&yaml, &input, &dir.join("out-run"), &dir.join("state-run"));

    let mut c = Cluster::start(&dir);
    c.pool("pr");
    c.worker("pr", "w1", &[]);
    c.worker("pr", "w2", &[]);
    let out = dir.join("out-nats");
    let job = c.submit("pr", &yaml, &input, &out);
    // Three crashes at different points of the job (each may catch workers mid-request:
    // a fetch lost with the server must not hang a worker).
    // Each crash comes once the job made progress since the previous one (the job may
    // finish before the later ones: the pool counts events in batches).
    let mut last = 0;
    for k in 0..3 {
        let ended =
            |s: &serde_json::Value| !matches!(s["state"].as_str(), Some("queued" | "running"));
        let s = c.wait_for("pr", &job, LONG, |s| count(s, "done") > last || ended(s));
        if k > 0 && ended(&s) {
            break;
        }
        assert_eq!(
            s["state"], "running",
            "the first restart must come mid-job: {s:#}"
        );
        last = count(&s, "done");
        c.server.kill();
        std::thread::sleep(Duration::from_millis(300 + 600 * k));
        c.server.restart().expect("restart nats-server");
    }
    let s = c.wait_end("pr", &job, LONG);
    assert_eq!(s["state"], "done", "{s:#}\n{}", c.logs());
    assert_eq!(count(&s, "done"), N, "{s:#}");
    assert_eq!(count(&s, "settled"), N, "each item settled once: {s:#}");
    assert_eq!(count(&s, "failed"), 0, "{s:#}");
    let (a, b) = (tree(&dir.join("out-run")), tree(&out));
    assert!(a == b, "outputs differ from `run`: {}", differences(&a, &b));
}

/// The paths whose content differs between two trees, or that only one of them has.
fn differences(a: &[(String, Vec<u8>)], b: &[(String, Vec<u8>)]) -> String {
    let (ma, mb): (
        std::collections::BTreeMap<_, _>,
        std::collections::BTreeMap<_, _>,
    ) = (
        a.iter().map(|(p, c)| (p, c)).collect(),
        b.iter().map(|(p, c)| (p, c)).collect(),
    );
    let mut out = Vec::new();
    for (p, c) in &ma {
        match mb.get(p) {
            None => out.push(format!("only in run: {p}")),
            Some(d) if d != c => out.push(format!("differs: {p}")),
            _ => {}
        }
    }
    out.extend(
        mb.keys()
            .filter(|p| !ma.contains_key(*p))
            .map(|p| format!("only in NATS: {p}")),
    );
    out.join(", ")
}

#[test]
fn a_poison_item_that_kills_its_workers_is_dead_lettered_and_the_rest_finishes() {
    if !available() {
        return;
    }
    let dir = tmpdir("nats-poison");
    let input = dir.join("in");
    write_panoramas(&input, 12, 128);
    let yaml = dir.join("p.yaml");
    pipeline(&yaml, &input, &dir.join("unused"));
    run_in_process(&yaml, &input, &dir.join("out-run"), &dir.join("state-run"));

    let mut c = Cluster::start(&dir);
    c.pool("pp");
    let poison = [("PANODECOMP_FAULT_ABORT_ITEM", "pano_005")];
    let mut workers = [c.worker("pp", "w0", &poison), c.worker("pp", "w1", &poison)];
    let out = dir.join("out-nats");
    let job = c.submit("pp", &yaml, &input, &out);
    // Supervise like systemd would: a worker that died is replaced.
    let mut deaths = 0;
    let t0 = std::time::Instant::now();
    let s = loop {
        for w in workers.iter_mut() {
            if !c.alive(*w) {
                deaths += 1;
                *w = c.worker("pp", &format!("w{}", 2 + deaths), &poison);
            }
        }
        let s = c.status("pp", &job);
        if !matches!(s["state"].as_str(), Some("queued" | "running")) {
            break s;
        }
        assert!(t0.elapsed() < LONG, "timed out: {s:#}\n{}", c.logs());
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(s["state"], "done_with_failures", "{s:#}");
    assert_eq!(count(&s, "done"), 11, "{s:#}");
    assert_eq!(count(&s, "failed"), 1, "{s:#}");
    // The pipeline allows 2 attempts: two workers died on it, the third delivery was
    // dead-lettered without running it.
    assert_eq!(deaths, 2, "{s:#}");
    let dead = s["dead_letters"].as_array().expect("dead letters");
    assert_eq!(dead.len(), 1);
    assert_eq!(dead[0]["item"], "pano_005");
    assert_eq!(dead[0]["stage"], "input");
    let err = dead[0]["error"].as_str().unwrap_or("");
    assert!(err.contains("lost") && err.contains("2 attempt"), "{err}");
    // Every other item's outputs are those of `run`.
    let expected: Vec<_> = tree(&dir.join("out-run"))
        .into_iter()
        .filter(|(p, _)| !p.starts_with("pano_005"))
        .collect();
    assert!(expected == tree(&out), "outputs differ from `run`");
}

#[test]
fn two_pools_on_one_server_do_not_mix_their_jobs() {
    if !available() {
        return;
    }
    let dir = tmpdir("nats-two-pools");
    let (in_a, in_b) = (dir.join("in-a"), dir.join("in-b"));
    write_panoramas(&in_a, 6, 128);
    write_panoramas(&in_b, 5, 128);
    let (ya, yb) = (dir.join("a.yaml"), dir.join("b.yaml"));
    pipeline(&ya, &in_a, &dir.join("unused"));
    pipeline(&yb, &in_b, &dir.join("unused"));

    let mut c = Cluster::start(&dir);
    c.pool("alpha");
    c.pool("beta");
    c.worker("alpha", "a1", &[]);
    let (out_a, out_b) = (dir.join("out-a"), dir.join("out-b"));
    let job_a = c.submit("alpha", &ya, &in_a, &out_a);
    let job_b = c.submit("beta", &yb, &in_b, &out_b);
    let s = c.wait_end("alpha", &job_a, LONG);
    assert_eq!(s["state"], "done");
    assert_eq!(count(&s, "done"), 6);
    // Pool beta has no worker: its job waits, untouched, and alpha never heard of it.
    // (Beta feeds its job on its own schedule: wait until all 5 items are queued.)
    let sb = c.wait_for("beta", &job_b, LONG, |s| s["pending"]["input"] == 5);
    assert_eq!(count(&sb, "done"), 0, "{sb:#}");
    assert!(!out_b.exists());
    let o = c.client("alpha", &["status", &job_b, "--json"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "pool alpha must not know beta's job"
    );
    // Beta's worker finishes beta's job alone.
    c.worker("beta", "b1", &[]);
    let sb = c.wait_end("beta", &job_b, LONG);
    assert_eq!(sb["state"], "done");
    assert_eq!(count(&sb, "done"), 5);
    assert_eq!(tree(&out_a).len(), 6 * 3);
    assert_eq!(tree(&out_b).len(), 5 * 3);
    // Cancel, on a pool without workers: the job stops and its waiting work is purged.
    c.pool("gamma");
    let job_c = c.submit("gamma", &ya, &in_a, &dir.join("out-c"));
    c.wait_for("gamma", &job_c, LONG, |s| s["pending"]["input"] == 6);
    let o = c.client("gamma", &["cancel", &job_c]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = c.status("gamma", &job_c);
    assert_eq!(s["state"], "cancelled");
    assert!(
        s["pending"].as_object().is_none_or(|p| p.is_empty()),
        "{s:#}"
    );
}

#[test]
fn the_pool_applies_its_caps_to_jobs_submitted_through_nats() {
    if !available() {
        return;
    }
    let dir = tmpdir("nats-caps");
    let mut c = Cluster::start(&dir);
    // A flag that means nothing to a NATS pool is refused, not ignored.
    let mut args = vec!["serve".to_string(), "--workers".into(), "2".into()];
    args.extend(c.conn("pc"));
    let o = std::process::Command::new(common::bin())
        .args(&args)
        .output()
        .expect("serve");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--workers") && err.contains("worker --nats"),
        "{err}"
    );

    c.pool_with("pc", &["--max-height", "100", "--max-jobs", "1"]);
    let (in_a, in_b) = (dir.join("in-a"), dir.join("in-b"));
    write_panoramas(&in_a, 3, 128);
    write_panoramas(&in_b, 4, 128);
    // Above --max-height: refused when the pool picks it up (it never reaches a worker).
    let big = dir.join("big.yaml");
    pipeline_sized(&big, &in_a, &dir.join("unused"), 128);
    let job = c.submit("pc", &big, &in_a, &dir.join("out-big"));
    let s = c.wait_end("pc", &job, LONG);
    assert_eq!(s["state"], "error", "{s:#}");
    let why = s["error"].as_str().unwrap_or("");
    assert!(
        why.contains("refused") && why.contains("max-height"),
        "{why}"
    );
    assert!(
        s["pending"].as_object().is_none_or(|p| p.is_empty()),
        "{s:#}"
    );
    // --max-jobs 1: a second job waits queued until the first one ends.
    let (ya, yb) = (dir.join("a.yaml"), dir.join("b.yaml"));
    pipeline_sized(&ya, &in_a, &dir.join("unused"), 64);
    pipeline_sized(&yb, &in_b, &dir.join("unused"), 64);
    let job_a = c.submit("pc", &ya, &in_a, &dir.join("out-a"));
    c.wait_for("pc", &job_a, LONG, |s| s["pending"]["input"] == 3);
    let job_b = c.submit("pc", &yb, &in_b, &dir.join("out-b"));
    std::thread::sleep(Duration::from_millis(1500));
    let sb = c.status("pc", &job_b);
    assert_eq!(sb["state"], "queued", "{sb:#}");
    assert!(
        sb["pending"].as_object().is_none_or(|p| p.is_empty()),
        "{sb:#}"
    );
    let o = c.client("pc", &["cancel", &job_a]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sb = c.wait_for("pc", &job_b, LONG, |s| s["pending"]["input"] == 4);
    assert_eq!(sb["state"], "running", "{sb:#}");
}
