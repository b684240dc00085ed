//! The long-running worker pool behind `panodecomp serve`: jobs submitted over an HTTP API
//! (axum) on localhost share the pool's worker slots fairly, are recorded in the state
//! folder, and continue by themselves after a pool restart.
//!
//! Security: every endpoint but `/healthz` needs `Authorization: Bearer <token>`, the token
//! being generated at first start and stored with 0600 permissions; a submitted pipeline may
//! read and write only under the pool's data roots (no `..`, no absolute paths outside the
//! roots, no symlink escapes); stage parameters naming files to read (model weights,
//! textures) may also point into the pool's model folders.

use crate::confine::{check_under_roots, PathNotAllowed};
use crate::job::{self, JobRecord, JobState};
use crate::pipeline::{Pipeline, SourceSpec};
use crate::registry::Registry;
use crate::runtime::{fair::FairShare, progress::JobProgress};
use crate::store::Store;
use axum::extract::{Path as AxPath, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The token file inside the state folder.
pub const TOKEN_FILE: &str = "token";
/// Where a running pool records its address.
pub const SERVER_FILE: &str = "server.json";

#[derive(Debug, thiserror::Error)]
pub enum PoolError {
    #[error(transparent)]
    Path(#[from] PathNotAllowed),
    #[error("stage `{stage}`, parameter `{param}`: {source}")]
    StageParam {
        stage: String,
        param: String,
        #[source]
        source: Box<PoolError>,
    },
    #[error("sink: {0}")]
    Sink(String),
    #[error("token file {path}: {source}")]
    Token {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// Reads the pool's token, creating it (0600) at first start.
pub fn load_or_create_token(state: &Path) -> Result<String, PoolError> {
    let path = state.join(TOKEN_FILE);
    let err = |source| PoolError::Token {
        path: path.display().to_string(),
        source,
    };
    if let Ok(t) = std::fs::read_to_string(&path) {
        let t = t.trim().to_string();
        if t.len() >= 32 {
            return Ok(t);
        }
    }
    std::fs::create_dir_all(state).map_err(err)?;
    use rand::RngCore;
    let mut bytes = [0u8; 32];
    rand::rng().fill_bytes(&mut bytes);
    let token = crate::store::hex(&bytes);
    let tmp = path.with_extension("tmp");
    {
        use std::io::Write;
        #[cfg(unix)]
        use std::os::unix::fs::OpenOptionsExt;
        let mut opts = std::fs::OpenOptions::new();
        opts.write(true).create(true).truncate(true);
        #[cfg(unix)]
        opts.mode(0o600);
        let mut f = opts.open(&tmp).map_err(err)?;
        f.write_all(token.as_bytes()).map_err(err)?;
        f.sync_all().map_err(err)?;
    }
    std::fs::rename(&tmp, &path).map_err(err)?;
    Ok(token)
}

/// Applies the data-root policy to every path of a pipeline: source and sink under `roots`;
/// path parameters of stages (relative ones taken from `cwd`, where the pool resolves them)
/// under `roots` or `read_roots`. Each checked path is replaced by its canonical form.
pub fn confine(
    p: &mut Pipeline,
    roots: &[PathBuf],
    read_roots: &[PathBuf],
    cwd: &Path,
    registry: &Registry,
) -> Result<(), PoolError> {
    let readable: Vec<PathBuf> = roots.iter().chain(read_roots).cloned().collect();
    for s in &mut p.stages {
        let Some(kind) = registry.get(&s.kind) else {
            continue;
        };
        for &param in kind.path_params() {
            let Some(v) = s.params.get(param).and_then(|v| v.as_str()) else {
                continue;
            };
            let path = cwd.join(v);
            let ok = check_under_roots(&path, &readable).map_err(|e| PoolError::StageParam {
                stage: s.id.clone(),
                param: param.to_string(),
                source: Box::new(e.into()),
            })?;
            s.params[param] = serde_json::Value::String(ok.display().to_string());
        }
    }
    let is_glob = matches!(p.source, SourceSpec::Glob(_));
    match &mut p.source {
        SourceSpec::Dir(d) | SourceSpec::Glob(d) | SourceSpec::Manifest(d) => {
            if is_glob {
                let (dir, pat) = match (d.parent(), d.file_name()) {
                    (Some(a), Some(b)) => (a.to_path_buf(), b.to_os_string()),
                    _ => (d.clone(), Default::default()),
                };
                *d = check_under_roots(&dir, roots)?.join(pat);
            } else {
                *d = check_under_roots(d, roots)?;
            }
        }
        SourceSpec::Synth(_) => {}
    }
    p.sink.dir = check_under_roots(&p.sink.dir, roots).map_err(|e| {
        PoolError::Sink(format!(
            "{e}; submit with `--out DIR` (a folder under one of the data roots), or start the pool with `--root` covering it"
        ))
    })?;
    // Manifest lines and directory entries are checked per item when the job reads them.
    p.input_roots = roots.to_vec();
    Ok(())
}

struct Running {
    stop: Arc<AtomicBool>,
    progress: Arc<JobProgress>,
    cancelled: Arc<AtomicBool>,
}

/// What one submission may ask for; each is a `serve` flag. Exceeding one is a 4xx answer.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Workers of one stage.
    pub max_workers: usize,
    /// Rayon threads of one stage worker.
    pub max_threads: usize,
    /// Height of the working size (and of synthetic scenes).
    pub max_height: usize,
    /// Jobs running or queued at once.
    pub max_jobs: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_workers: 8,
            max_threads: 8,
            max_height: 2048,
            max_jobs: 16,
        }
    }
}

impl Limits {
    /// Checks a submitted pipeline against the caps of stages and sizes.
    pub fn check(&self, p: &Pipeline) -> Result<(), String> {
        for s in &p.stages {
            if s.workers > self.max_workers {
                return Err(format!(
                    "stage `{}` asks for {} workers; this pool allows at most {} (serve --max-workers)",
                    s.id, s.workers, self.max_workers
                ));
            }
            if s.threads > self.max_threads {
                return Err(format!(
                    "stage `{}` asks for {} threads; this pool allows at most {} (serve --max-threads)",
                    s.id, s.threads, self.max_threads
                ));
            }
        }
        if p.size.0 > self.max_height {
            return Err(format!(
                "working size {}x{} is above this pool's limit of height {} (serve --max-height)",
                p.size.0, p.size.1, self.max_height
            ));
        }
        Ok(())
    }
}

/// The pool: its store, slots and running jobs.
pub struct Pool {
    pub store: Store,
    pub registry: Registry,
    pub roots: Vec<PathBuf>,
    /// Folders stage path parameters may also read from (the pool's models).
    pub read_roots: Vec<PathBuf>,
    pub share: Arc<FairShare>,
    pub limits: Limits,
    token: String,
    running: Mutex<HashMap<String, Running>>,
    metrics: Option<metrics_exporter_prometheus::PrometheusHandle>,
    shutdown: Arc<AtomicBool>,
}

#[derive(Deserialize, Serialize)]
pub struct SubmitRequest {
    /// The pipeline file's text.
    pub pipeline_yaml: String,
    /// A name for error messages (the file name).
    #[serde(default)]
    pub file: Option<String>,
    /// Replace the source by this directory of images.
    #[serde(default)]
    pub input: Option<String>,
    /// Replace the sink's folder.
    #[serde(default)]
    pub out: Option<String>,
}

#[derive(Serialize, Deserialize)]
pub struct JobView {
    pub id: String,
    pub name: String,
    pub state: JobState,
    pub summary: Option<crate::runtime::Summary>,
    pub error: Option<String>,
    pub progress: Option<crate::runtime::progress::ProgressSnapshot>,
    pub failed_items: Vec<crate::store::DeadLetter>,
    pub slots_held: usize,
}

impl Pool {
    pub fn new(
        store: Store,
        roots: Vec<PathBuf>,
        read_roots: Vec<PathBuf>,
        workers: usize,
        limits: Limits,
        metrics: Option<metrics_exporter_prometheus::PrometheusHandle>,
    ) -> Result<Arc<Pool>, PoolError> {
        let token = load_or_create_token(store.root())?;
        Ok(Arc::new(Pool {
            store,
            registry: crate::registry::standard(),
            roots,
            read_roots,
            share: FairShare::new(workers),
            limits,
            token,
            running: Mutex::new(HashMap::new()),
            metrics,
            shutdown: Arc::new(AtomicBool::new(false)),
        }))
    }

    /// Starts every job left unfinished by an earlier pool.
    pub fn resume_all(self: &Arc<Self>) {
        let jobs: Vec<JobRecord> = self.store.jobs().unwrap_or_default();
        for j in jobs {
            if j.state.resumable() {
                tracing::info!(job = %j.id, "resuming job after pool start");
                self.start(j);
            }
        }
    }

    fn start(self: &Arc<Self>, mut record: JobRecord) {
        let stop = Arc::new(AtomicBool::new(false));
        let cancelled = Arc::new(AtomicBool::new(false));
        let progress = JobProgress::new();
        {
            let mut g = self.running.lock().unwrap_or_else(|p| p.into_inner());
            if g.contains_key(&record.id) {
                return;
            }
            g.insert(
                record.id.clone(),
                Running {
                    stop: stop.clone(),
                    progress: progress.clone(),
                    cancelled: cancelled.clone(),
                },
            );
        }
        let pool = self.clone();
        std::thread::spawn(move || {
            let r = job::run(
                &pool.store,
                &pool.registry,
                &mut record,
                stop,
                pool.share.clone(),
                progress,
            );
            if let Err(e) = &r {
                tracing::error!(job = %record.id, error = %e, "job failed");
            }
            if cancelled.load(Ordering::SeqCst) {
                record.state = JobState::Cancelled;
                let _ = pool.store.put_job(&record.id, &record);
                let _ = pool.store.flush();
            } else if pool.shutdown.load(Ordering::SeqCst) {
                // Interrupted by the pool stopping: resumes at the next start.
                record.state = JobState::Interrupted;
                let _ = pool.store.put_job(&record.id, &record);
                let _ = pool.store.flush();
            }
            pool.running
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .remove(&record.id);
        });
    }

    /// Validates, confines and starts a submitted pipeline; returns its job id.
    pub fn submit(self: &Arc<Self>, req: SubmitRequest) -> Result<String, (StatusCode, String)> {
        let base = self.roots.first().cloned().unwrap_or_default();
        let file = req.file.clone().unwrap_or_else(|| "submitted.yaml".into());
        let mut p = Pipeline::parse(&req.pipeline_yaml, &file, &base, &self.registry)
            .map_err(|e| (StatusCode::UNPROCESSABLE_ENTITY, e.to_string()))?;
        let abs = |s: &str| {
            let p = PathBuf::from(s);
            if p.is_absolute() {
                p
            } else {
                base.join(p)
            }
        };
        if let Some(i) = &req.input {
            p.set_input_dir(abs(i), &self.registry)
                .map_err(|e| (StatusCode::UNPROCESSABLE_ENTITY, e))?;
        }
        match &req.out {
            Some(o) => p.sink.dir = abs(o),
            None => p.sink.dir = self.default_sink(&p, &base),
        }
        self.limits
            .check(&p)
            .map_err(|e| (StatusCode::UNPROCESSABLE_ENTITY, e))?;
        {
            let running = self.running.lock().unwrap_or_else(|p| p.into_inner()).len();
            if running >= self.limits.max_jobs {
                return Err((
                    StatusCode::TOO_MANY_REQUESTS,
                    format!(
                        "the pool runs {running} jobs, its limit (serve --max-jobs {}); submit again when one has finished",
                        self.limits.max_jobs
                    ),
                ));
            }
        }
        let cwd = std::env::current_dir().unwrap_or_default();
        confine(&mut p, &self.roots, &self.read_roots, &cwd, &self.registry)
            .map_err(|e| (StatusCode::FORBIDDEN, e.to_string()))?;
        let mut record = JobRecord::new(p, req.pipeline_yaml);
        if let Ok(Some(old)) = self.store.get_job::<JobRecord>(&record.id) {
            if self
                .running
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .contains_key(&old.id)
            {
                return Ok(old.id);
            }
            record.created_ms = old.created_ms;
        }
        self.store
            .put_job(&record.id, &record)
            .map_err(|e| (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
        let _ = self.store.flush();
        let id = record.id.clone();
        self.start(record);
        Ok(id)
    }

    /// Where a submission without `out` writes: a relative `sink.dir` of the pipeline (such
    /// as the shipped `../out/decompose`, written relative to the repository's `pipelines/`)
    /// is placed under the data root that holds the input (else the first root), with its
    /// `..` and `.` components dropped: `ROOT/out/decompose`. An absolute one is kept, and
    /// [`confine`] refuses it when it lies outside every root.
    fn default_sink(&self, p: &Pipeline, base: &Path) -> PathBuf {
        let Ok(written) = p.sink.dir.strip_prefix(base) else {
            return p.sink.dir.clone();
        };
        let rest: PathBuf = written
            .components()
            .filter(|c| matches!(c, std::path::Component::Normal(_)))
            .collect();
        let input = match &p.source {
            SourceSpec::Dir(d) | SourceSpec::Glob(d) | SourceSpec::Manifest(d) => Some(d.clone()),
            SourceSpec::Synth(_) => None,
        };
        let root = input
            .and_then(|d| {
                let d = d.canonicalize().unwrap_or(d);
                self.roots.iter().find(|r| d.starts_with(r)).cloned()
            })
            .unwrap_or_else(|| base.to_path_buf());
        root.join(rest)
    }

    pub fn view(&self, id: &str) -> Option<JobView> {
        let rec: JobRecord = self.store.get_job(id).ok().flatten()?;
        let g = self.running.lock().unwrap_or_else(|p| p.into_inner());
        let progress = g.get(id).map(|r| r.progress.snapshot());
        drop(g);
        Some(JobView {
            id: rec.id.clone(),
            name: rec.name,
            state: rec.state,
            summary: rec.summary,
            error: rec.error,
            progress,
            failed_items: self.store.dead_letters(id).unwrap_or_default(),
            slots_held: self.share.held().get(id).copied().unwrap_or(0),
        })
    }

    pub fn cancel(&self, id: &str) -> bool {
        let g = self.running.lock().unwrap_or_else(|p| p.into_inner());
        match g.get(id) {
            Some(r) => {
                r.cancelled.store(true, Ordering::SeqCst);
                r.stop.store(true, Ordering::SeqCst);
                true
            }
            None => {
                drop(g);
                if let Ok(Some(mut rec)) = self.store.get_job::<JobRecord>(id) {
                    if rec.state.resumable() {
                        rec.state = JobState::Cancelled;
                        let _ = self.store.put_job(id, &rec);
                        let _ = self.store.flush();
                    }
                    true
                } else {
                    false
                }
            }
        }
    }

    /// Stops every job (they become `interrupted` and resume at the next start).
    pub fn stop_all(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
        for r in self
            .running
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .values()
        {
            r.stop.store(true, Ordering::SeqCst);
        }
    }

    /// Waits until no job runs.
    pub fn wait_idle(&self) {
        while !self
            .running
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_empty()
        {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }

    fn authorized(&self, headers: &HeaderMap) -> bool {
        headers
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .is_some_and(|t| constant_time_eq(t.trim().as_bytes(), self.token.as_bytes()))
    }
}

/// Compares secrets (bearer tokens) in time independent of where they differ; also used
/// by the NATS pool's API (`crate::distributed::http`).
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

type Shared = Arc<Pool>;

fn no_such_job() -> Response {
    (
        StatusCode::NOT_FOUND,
        Json(serde_json::json!({"error": "no such job"})),
    )
        .into_response()
}

/// Middleware on every route but `/healthz`: the request must carry the pool's token.
async fn require_token(
    State(pool): State<Shared>,
    headers: HeaderMap,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    if pool.authorized(&headers) {
        next.run(req).await
    } else {
        (StatusCode::UNAUTHORIZED, "missing or wrong bearer token\n").into_response()
    }
}

/// Runs blocking pool work off the async runtime's threads.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, Response> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response())
}

async fn submit_h(State(pool): State<Shared>, Json(req): Json<SubmitRequest>) -> Response {
    match blocking(move || pool.submit(req)).await {
        Ok(Ok(id)) => (StatusCode::CREATED, Json(serde_json::json!({ "id": id }))).into_response(),
        Ok(Err((code, msg))) => (code, Json(serde_json::json!({ "error": msg }))).into_response(),
        Err(r) => r,
    }
}

async fn list_h(State(pool): State<Shared>) -> Response {
    match blocking(move || {
        let jobs: Vec<JobRecord> = pool.store.jobs().unwrap_or_default();
        jobs.iter()
            .filter_map(|j| pool.view(&j.id))
            .collect::<Vec<_>>()
    })
    .await
    {
        Ok(v) => Json(v).into_response(),
        Err(r) => r,
    }
}

async fn get_h(State(pool): State<Shared>, AxPath(id): AxPath<String>) -> Response {
    match blocking(move || pool.view(&id)).await {
        Ok(Some(v)) => Json(v).into_response(),
        Ok(None) => no_such_job(),
        Err(r) => r,
    }
}

async fn cancel_h(State(pool): State<Shared>, AxPath(id): AxPath<String>) -> Response {
    match blocking(move || pool.cancel(&id)).await {
        Ok(true) => Json(serde_json::json!({"cancelled": true})).into_response(),
        Ok(false) => no_such_job(),
        Err(r) => r,
    }
}

async fn metrics_h(State(pool): State<Shared>) -> Response {
    match &pool.metrics {
        Some(h) => h.render().into_response(),
        None => (StatusCode::NOT_FOUND, "metrics exporter not installed\n").into_response(),
    }
}

/// The HTTP API.
pub fn router(pool: Arc<Pool>) -> Router {
    let api = Router::new()
        .route("/jobs", post(submit_h).get(list_h))
        .route("/jobs/{id}", get(get_h))
        .route("/jobs/{id}/cancel", post(cancel_h))
        .route("/metrics", get(metrics_h))
        .route_layer(axum::middleware::from_fn_with_state(
            pool.clone(),
            require_token,
        ));
    Router::new()
        .route("/healthz", get(|| async { "ok\n" }))
        .merge(api)
        .with_state(pool)
}
