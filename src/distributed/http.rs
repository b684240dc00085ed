//! The HTTP API of a NATS pool (`serve --nats`), the same routes and bearer token as the
//! one-machine pool's ([`crate::pool::router`]): `POST /jobs`, `GET /jobs`,
//! `GET /jobs/{id}`, `POST /jobs/{id}/cancel`, and `/healthz` without a token. Submitted
//! pipelines are confined to the pool's data roots and checked against its caps
//! (`serve --max-*`: 422 above a stage or size cap, 429 at `--max-jobs` jobs queued or
//! running) like the one-machine pool's ([`crate::pool::confine`], [`Limits`]).

use super::coordinator::{cancel_job, job_status, submit_job};
use super::PoolHandles;
use crate::job::JobState;
use crate::pipeline::Pipeline;
use crate::pool::{confine, Limits, SubmitRequest};
use crate::registry::Registry;
use axum::extract::{Path as AxPath, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use std::path::PathBuf;
use std::sync::Arc;

/// What the API needs.
pub struct Api {
    pub pool: PoolHandles,
    pub token: String,
    /// Folders submitted pipelines may read and write.
    pub roots: Vec<PathBuf>,
    /// Folders stage parameters (models) may read.
    pub read_roots: Vec<PathBuf>,
    pub registry: Registry,
    /// The pool's caps, checked at submission like the one-machine pool's.
    pub limits: Limits,
}

type Shared = Arc<Api>;

fn err(code: StatusCode, msg: impl std::fmt::Display) -> Response {
    (code, Json(serde_json::json!({ "error": msg.to_string() }))).into_response()
}

async fn require_token(
    State(api): State<Shared>,
    headers: HeaderMap,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let given = headers
        .get("authorization")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .unwrap_or("");
    if crate::pool::constant_time_eq(given.as_bytes(), api.token.as_bytes()) {
        next.run(req).await
    } else {
        (StatusCode::UNAUTHORIZED, "missing or wrong bearer token\n").into_response()
    }
}

async fn submit_h(State(api): State<Shared>, Json(req): Json<SubmitRequest>) -> Response {
    let base = api.roots.first().cloned().unwrap_or_default();
    let file = req.file.clone().unwrap_or_else(|| "submitted.yaml".into());
    let mut p = match Pipeline::parse(&req.pipeline_yaml, &file, &base, &api.registry) {
        Ok(p) => p,
        Err(e) => return err(StatusCode::UNPROCESSABLE_ENTITY, e),
    };
    let abs = |s: &str| {
        let p = PathBuf::from(s);
        if p.is_absolute() {
            p
        } else {
            base.join(p)
        }
    };
    if let Some(i) = &req.input {
        if let Err(e) = p.set_input_dir(abs(i), &api.registry) {
            return err(StatusCode::UNPROCESSABLE_ENTITY, e);
        }
    }
    if let Some(o) = &req.out {
        p.sink.dir = abs(o);
    }
    if let Err(e) = api.limits.check(&p) {
        return err(StatusCode::UNPROCESSABLE_ENTITY, e);
    }
    let active = match api.pool.jobs().await {
        Ok(jobs) => jobs
            .iter()
            .filter(|j| matches!(j.record.state, JobState::Queued | JobState::Running))
            .count(),
        Err(e) => return err(StatusCode::SERVICE_UNAVAILABLE, e),
    };
    if active >= api.limits.max_jobs {
        return err(
            StatusCode::TOO_MANY_REQUESTS,
            format!(
                "the pool has {active} jobs queued or running, its limit (serve --max-jobs {}); submit again when one has finished",
                api.limits.max_jobs
            ),
        );
    }
    let cwd = std::env::current_dir().unwrap_or_default();
    if let Err(e) = confine(&mut p, &api.roots, &api.read_roots, &cwd, &api.registry) {
        return err(StatusCode::FORBIDDEN, e);
    }
    let mut name = p.sink.dir.file_name().unwrap_or_default().to_os_string();
    name.push(".artifacts");
    let artifacts = p.sink.dir.with_file_name(name);
    match submit_job(&api.pool, p, req.pipeline_yaml, artifacts).await {
        Ok((id, _)) => (StatusCode::CREATED, Json(serde_json::json!({ "id": id }))).into_response(),
        Err(e) => err(StatusCode::SERVICE_UNAVAILABLE, e),
    }
}

async fn list_h(State(api): State<Shared>) -> Response {
    let jobs = match api.pool.jobs().await {
        Ok(j) => j,
        Err(e) => return err(StatusCode::SERVICE_UNAVAILABLE, e),
    };
    let mut out = Vec::new();
    for j in jobs {
        match job_status(&api.pool, &j.record.id).await {
            Ok(Some(s)) => out.push(s),
            Ok(None) => {}
            Err(e) => return err(StatusCode::SERVICE_UNAVAILABLE, e),
        }
    }
    Json(out).into_response()
}

async fn get_h(State(api): State<Shared>, AxPath(id): AxPath<String>) -> Response {
    match job_status(&api.pool, &id).await {
        Ok(Some(s)) => Json(s).into_response(),
        Ok(None) => err(StatusCode::NOT_FOUND, "no such job"),
        Err(e) => err(StatusCode::SERVICE_UNAVAILABLE, e),
    }
}

async fn cancel_h(State(api): State<Shared>, AxPath(id): AxPath<String>) -> Response {
    match cancel_job(&api.pool, &id).await {
        Ok(true) => Json(serde_json::json!({ "cancelled": true })).into_response(),
        Ok(false) => err(StatusCode::NOT_FOUND, "no such job"),
        Err(e) => err(StatusCode::SERVICE_UNAVAILABLE, e),
    }
}

/// The HTTP API of a NATS pool.
pub fn router(api: Arc<Api>) -> Router {
    let routes = Router::new()
        .route("/jobs", post(submit_h).get(list_h))
        .route("/jobs/{id}", get(get_h))
        .route("/jobs/{id}/cancel", post(cancel_h))
        .route_layer(axum::middleware::from_fn_with_state(
            api.clone(),
            require_token,
        ));
    Router::new()
        .route("/healthz", get(|| async { "ok\n" }))
        .merge(routes)
        .with_state(api)
}
