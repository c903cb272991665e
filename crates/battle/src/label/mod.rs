//! `battle label`: a local web page on which a person answers the pending preference queries
//! of a running `battle pbrl` / `battle attack` (or a `battle robust-train` attacker) whose teacher
//! is `file:PATH`.
//!
//! The server reads the run's `config.toml` (task, seed, teacher, budget), its queries from
//! `PATH.pending.jsonl` (only the lines of this run's id, [`pbrl::run_id`]; read incrementally)
//! and its answers from the labels file `PATH`, and appends each answer to `PATH` as one line
//! ([`pbrl::append_label`]), the format the run's [`pbrl::FileTeacher`] reads. It shows the
//! latest round's open queries one by one: the two segments side by side (left = σ⁰ = label 0,
//! right = σ¹ = label 1) as looping animations ([`media`]), their episode steps, buttons and
//! the keys ← → = s (left, right, equal, skip) and u (undo the last answer).
//!
//! **Security.** It binds to 127.0.0.1 unless told otherwise, every request must carry the
//! random token printed in the URL (`?t=…`; none: 401, a wrong one: 403), only fixed routes
//! exist (a query id and a side are parsed as numbers; nothing from a request names a file),
//! and a bad form is a 4xx that changes nothing. The page embeds its script and style; it loads
//! nothing from elsewhere (`Content-Security-Policy: default-src 'self'`).

pub mod media;

use axum::Router;
use axum::body::Body;
use axum::extract::{Path as UrlPath, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{get, post};
use media::Media;
use pbrl::{Answer, LabelLine, PendingSegmentData, TeacherSpec};
use serde::Serialize;
use std::collections::{HashMap, VecDeque};
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The page (HTML, style and script in one file, embedded in the binary).
const PAGE: &str = include_str!("page.html");
/// Pictures kept rendered.
const MEDIA_CACHE: usize = 24;
/// Open queries listed in one state answer.
const MAX_LISTED: usize = 500;

/// `battle label`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct LabelArgs {
    /// The run dir of a running (or interrupted) `battle pbrl` or `battle attack` whose
    /// teacher is `file:PATH`.
    #[arg(long, value_name = "RUN_DIR")]
    pub run: PathBuf,
    /// The TCP port (0: any free port; the URL printed names it).
    #[arg(long, default_value_t = 8787)]
    pub port: u16,
    /// The address to listen on; anything but a loopback address makes the page reachable
    /// from other machines (the token still guards it).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
}

/// Errors of `battle label`.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// The run dir's `config.toml` cannot be read or lacks what the page needs.
    #[error("`{}`: {reason}", .path.display())]
    Config {
        /// The config file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The run's teacher is not a labels file.
    #[error(
        "the run's teacher is `{teacher}`: `battle label` needs a `file:PATH` teacher (start the run with `--teacher file:labels.jsonl --set teacher_wait=true`)"
    )]
    NotFileTeacher {
        /// The teacher spec.
        teacher: String,
    },
    /// The pending or labels file.
    #[error(transparent)]
    Pbrl(#[from] pbrl::PbrlError),
    /// The server could not listen or serve.
    #[error("listening on {addr}: {source}")]
    Serve {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
}

/// What the page needs to know of the run.
#[derive(Clone, Debug, Serialize)]
pub struct RunInfo {
    /// The run dir.
    pub dir: PathBuf,
    /// `pbrl` or `attack`.
    pub command: String,
    /// The task.
    pub task: String,
    /// The run's id in the pending and labels files.
    pub run_id: String,
    /// The label budget (`feedback`).
    pub feedback: u64,
    /// The labels file.
    pub labels: PathBuf,
    /// The pending file.
    pub pending: PathBuf,
    /// Whether the run waits for labels (`teacher_wait`).
    pub wait: bool,
    /// Whether the segments are drawn as frames (else plotted).
    pub frames: bool,
    /// The attack target drawn for a custom scenario's `custom.target`.
    #[serde(skip)]
    pub attack_target: Option<[f64; 3]>,
}

impl RunInfo {
    /// Reads the run dir's `config.toml` (of `battle pbrl` or `battle attack`, or of
    /// `battle robust-train`, whose attacker's teacher keys are in `[attack]`).
    pub fn open(dir: &Path) -> Result<RunInfo, LabelError> {
        let path = dir.join(crate::CONFIG_FILE);
        let bad = |reason: String| LabelError::Config {
            path: path.clone(),
            reason,
        };
        let text = autodiff::read_text_file(&path).map_err(|e| bad(e.to_string()))?;
        let v: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        // A `battle robust-train` run keeps its attacker's teacher keys in `[attack]`.
        let robust = v
            .get("adversary")
            .and(v.get("attack"))
            .and_then(|a| a.as_table());
        let keys = robust.unwrap_or(&v);
        let what = "(not a `battle pbrl`, `battle attack` or `battle robust-train` run)";
        let string = |t: &toml::Table, k: &str| {
            t.get(k)
                .and_then(|x| x.as_str())
                .map(str::to_owned)
                .ok_or_else(|| bad(format!("no `{k}` {what}")))
        };
        let int = |t: &toml::Table, k: &str| {
            t.get(k)
                .and_then(|x| x.as_integer())
                .and_then(|x| u64::try_from(x).ok())
                .ok_or_else(|| bad(format!("no `{k}` {what}")))
        };
        let teacher = string(keys, "teacher")?;
        let (task, seed) = (string(&v, "task")?, int(&v, "seed")?);
        let feedback = int(keys, "feedback")?;
        let command = match (robust, v.contains_key("victim")) {
            (Some(_), _) => "robust-train",
            (None, true) => "attack",
            (None, false) => "pbrl",
        };
        let labels = match TeacherSpec::parse(&teacher) {
            Ok(TeacherSpec::File(p)) => p,
            _ => return Err(LabelError::NotFileTeacher { teacher }),
        };
        let attack_target = (keys.get("scenario").and_then(|s| s.as_str()) == Some("custom"))
            .then(|| keys.get("custom")?.get("target")?.as_array().cloned())
            .flatten()
            .and_then(|a| {
                let xs: Vec<f64> = a
                    .iter()
                    .filter_map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
                    .collect();
                <[f64; 3]>::try_from(xs).ok()
            });
        Ok(RunInfo {
            dir: dir.to_path_buf(),
            command: command.into(),
            frames: media::can_draw(&task),
            task,
            run_id: pbrl::run_id(dir, seed),
            feedback,
            pending: pbrl::pending_path(&labels),
            labels,
            wait: keys
                .get("teacher_wait")
                .and_then(|x| x.as_bool())
                .unwrap_or(false),
            attack_target,
        })
    }
}

/// One query of the run's pending file.
struct Entry {
    id: u64,
    round: Option<usize>,
    starts: [Option<usize>; 2],
    steps: usize,
    segments: Arc<[PendingSegmentData; 2]>,
}

/// The server's view of the files.
struct Inner {
    offset: u64,
    entries: Vec<Entry>,
    index: HashMap<u64, usize>,
    /// Answers given on this page, in order (what undo takes back).
    history: Vec<LabelLine>,
    media: HashMap<(u64, usize), Arc<Media>>,
    media_order: VecDeque<(u64, usize)>,
}

struct Shared {
    run: RunInfo,
    token: String,
    inner: Mutex<Inner>,
}

/// A query as the page lists it.
#[derive(Serialize)]
struct QueryView {
    query_id: u64,
    round: Option<usize>,
    start: [Option<usize>; 2],
    steps: usize,
}

/// What `/state` answers.
#[derive(Serialize)]
struct StateView<'a> {
    run: &'a RunInfo,
    /// Queries of this run listed in the pending file (what the budget has spent on the page).
    asked: usize,
    /// Those answered in the labels file.
    answered: usize,
    /// The latest round: its index, queries and answered queries.
    round: Option<usize>,
    round_total: usize,
    round_answered: usize,
    /// The latest round's open queries, in order.
    open: Vec<QueryView>,
    /// Open queries of earlier rounds (the run has moved past them).
    stale: usize,
    /// The last answer given on this page, which undo takes back.
    last: Option<LastView>,
    /// Whether the run has finished (its `summary.json` exists).
    finished: bool,
}

#[derive(Serialize)]
struct LastView {
    query_id: u64,
    label: &'static str,
}

fn label_name(a: Answer) -> &'static str {
    match a {
        Answer::Prefer0 => "left",
        Answer::Prefer1 => "right",
        Answer::Equal => "equal",
        Answer::Skip => "skip",
    }
}

impl Shared {
    /// The mutable state (a panicked holder leaves it usable: every write is a whole file).
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Reads what was appended to the pending file since the last call.
    fn refresh(&self, inner: &mut Inner) -> Result<(), LabelError> {
        let (new, end) =
            pbrl::read_pending_queries(&self.run.pending, inner.offset, Some(&self.run.run_id))?;
        if end < inner.offset {
            // The file was replaced: start over.
            inner.entries.clear();
            inner.index.clear();
        }
        inner.offset = end;
        for q in new {
            if inner.index.contains_key(&q.query_id) {
                continue;
            }
            inner.index.insert(q.query_id, inner.entries.len());
            inner.entries.push(Entry {
                id: q.query_id,
                round: q.round,
                starts: [q.segments[0].start, q.segments[1].start],
                steps: q.segments[0].obs.len(),
                segments: Arc::new(q.segments),
            });
        }
        Ok(())
    }

    /// This run's answers in the labels file (its own lines and lines without `run_id`).
    fn answers(&self) -> Result<HashMap<u64, Answer>, LabelError> {
        if !self.run.labels.exists() {
            return Ok(HashMap::new());
        }
        let (lines, _) = pbrl::read_labels_lenient(&self.run.labels)?;
        let mut out = HashMap::new();
        for l in lines.iter().filter(|l| l.run_id.is_none()) {
            out.insert(l.query_id, l.answer);
        }
        for l in lines
            .iter()
            .filter(|l| l.run_id.as_deref() == Some(&self.run.run_id))
        {
            out.insert(l.query_id, l.answer);
        }
        Ok(out)
    }

    fn state_json(&self, inner: &mut Inner) -> Result<serde_json::Value, LabelError> {
        self.refresh(inner)?;
        let answers = self.answers()?;
        let round = inner.entries.iter().filter_map(|e| e.round).max();
        let in_round = |e: &&Entry| e.round == round;
        let round_total = inner.entries.iter().filter(in_round).count();
        let open: Vec<QueryView> = inner
            .entries
            .iter()
            .filter(in_round)
            .filter(|e| !answers.contains_key(&e.id))
            .take(MAX_LISTED)
            .map(|e| QueryView {
                query_id: e.id,
                round: e.round,
                start: e.starts,
                steps: e.steps,
            })
            .collect();
        let answered = inner
            .entries
            .iter()
            .filter(|e| answers.contains_key(&e.id))
            .count();
        let round_open = inner
            .entries
            .iter()
            .filter(in_round)
            .filter(|e| !answers.contains_key(&e.id))
            .count();
        let stale = inner.entries.len() - answered - round_open;
        let view = StateView {
            run: &self.run,
            asked: inner.entries.len(),
            answered,
            round,
            round_total,
            round_answered: round_total - round_open,
            open,
            stale,
            last: inner.history.last().map(|l| LastView {
                query_id: l.query_id,
                label: label_name(l.answer),
            }),
            finished: self.run.dir.join(crate::SUMMARY_FILE).exists(),
        };
        Ok(serde_json::to_value(view).unwrap_or_default())
    }
}

/// A response with the page's headers: no caching, no referrer (the token is in the URL).
fn respond(status: StatusCode, content_type: &'static str, body: impl Into<Body>) -> Response {
    let mut r = Response::new(body.into());
    *r.status_mut() = status;
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src 'self'; frame-ancestors 'none'",
        ),
    );
    r
}

fn text(status: StatusCode, msg: impl Into<String>) -> Response {
    respond(status, "text/plain; charset=utf-8", msg.into())
}

fn json(status: StatusCode, v: &serde_json::Value) -> Response {
    respond(status, "application/json", v.to_string())
}

fn server_error(e: impl std::fmt::Display) -> Response {
    text(StatusCode::INTERNAL_SERVER_ERROR, e.to_string())
}

/// The `t` parameter of a query string.
fn token_of(query: Option<&str>) -> Option<&str> {
    query?.split('&').find_map(|kv| kv.strip_prefix("t="))
}

/// Compares in time independent of where the strings differ.
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

async fn check_token(State(s): State<Arc<Shared>>, req: Request, next: Next) -> Response {
    match token_of(req.uri().query()) {
        None => text(
            StatusCode::UNAUTHORIZED,
            "this page needs the token printed by `battle label` (open the URL it printed)",
        ),
        Some(t) if !same(t, &s.token) => text(StatusCode::FORBIDDEN, "wrong token"),
        Some(_) => next.run(req).await,
    }
}

async fn page() -> Response {
    respond(StatusCode::OK, "text/html; charset=utf-8", PAGE)
}

async fn state(State(s): State<Arc<Shared>>) -> Response {
    blocking(&s, |shared| shared.state_json(&mut shared.lock()))
        .await
        .map_or_else(|e| e, |v| json(StatusCode::OK, &v))
}

/// Runs `f` on the blocking pool (files are read and written there); its error, or a panic, is
/// a 500 response.
async fn blocking<T, E>(
    shared: &Arc<Shared>,
    f: impl FnOnce(&Shared) -> Result<T, E> + Send + 'static,
) -> Result<T, Response>
where
    T: Send + 'static,
    E: std::fmt::Display + Send + 'static,
{
    let shared = shared.clone();
    match tokio::task::spawn_blocking(move || f(&shared)).await {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(server_error(e)),
        Err(e) => Err(server_error(e)),
    }
}

async fn media_route(
    State(s): State<Arc<Shared>>,
    UrlPath((id, side)): UrlPath<(String, String)>,
) -> Response {
    let (Ok(id), Ok(side)) = (id.parse::<u64>(), side.parse::<usize>()) else {
        return text(StatusCode::BAD_REQUEST, "expected /media/QUERY_ID/0 or /1");
    };
    if side > 1 {
        return text(StatusCode::BAD_REQUEST, "the side is 0 (left) or 1 (right)");
    }
    let r = blocking(&s, move |shared| -> Result<Option<Arc<Media>>, String> {
        let segments = {
            let mut inner = shared.lock();
            if let Some(m) = inner.media.get(&(id, side)) {
                return Ok(Some(m.clone()));
            }
            shared.refresh(&mut inner).map_err(|e| e.to_string())?;
            match inner.index.get(&id) {
                Some(&i) => inner.entries[i].segments.clone(),
                None => return Ok(None),
            }
        };
        let m = Arc::new(
            media::render(&shared.run.task, shared.run.attack_target, &segments, side)
                .map_err(|e| e.to_string())?,
        );
        let mut inner = shared.lock();
        inner.media.insert((id, side), m.clone());
        inner.media_order.push_back((id, side));
        while inner.media_order.len() > MEDIA_CACHE {
            if let Some(k) = inner.media_order.pop_front() {
                inner.media.remove(&k);
            }
        }
        Ok(Some(m))
    })
    .await;
    match r {
        Ok(Some(m)) => respond(StatusCode::OK, m.content_type, m.bytes.clone()),
        Ok(None) => text(StatusCode::NOT_FOUND, format!("no pending query {id}")),
        Err(e) => e,
    }
}

/// Parses `query_id=…&label=…` (urlencoded; the labels `left`, `right`, `equal`, `skip`).
fn parse_label_form(body: &[u8]) -> Result<(u64, Answer), String> {
    let text = std::str::from_utf8(body).map_err(|_| "the form is not UTF-8".to_string())?;
    let (mut id, mut label) = (None, None);
    for kv in text.split('&').filter(|kv| !kv.is_empty()) {
        let (k, v) = kv
            .split_once('=')
            .ok_or(format!("`{kv}` is not key=value"))?;
        match k {
            "query_id" if id.is_none() => {
                id = Some(
                    v.parse::<u64>()
                        .map_err(|_| format!("query_id `{v}` is not a number"))?,
                )
            }
            "label" if label.is_none() => {
                label = Some(match v {
                    "left" | "0" => Answer::Prefer0,
                    "right" | "1" => Answer::Prefer1,
                    "equal" => Answer::Equal,
                    "skip" => Answer::Skip,
                    _ => return Err(format!("label `{v}`: expected left, right, equal or skip")),
                })
            }
            _ => return Err(format!("unexpected field `{k}`")),
        }
    }
    match (id, label) {
        (Some(i), Some(l)) => Ok((i, l)),
        _ => Err("the form needs query_id and label".into()),
    }
}

async fn label(State(s): State<Arc<Shared>>, body: axum::body::Bytes) -> Response {
    let form = match parse_label_form(&body) {
        Ok(f) => f,
        Err(e) => return text(StatusCode::BAD_REQUEST, e),
    };
    let r = blocking(&s, move |shared| -> Result<Response, LabelError> {
        let (id, answer) = form;
        let mut inner = shared.lock();
        shared.refresh(&mut inner)?;
        if !inner.index.contains_key(&id) {
            return Ok(text(
                StatusCode::NOT_FOUND,
                format!("query {id} is not a pending query of this run"),
            ));
        }
        if shared.answers()?.contains_key(&id) {
            return Ok(text(
                StatusCode::CONFLICT,
                format!("query {id} is already answered"),
            ));
        }
        let line = LabelLine {
            run_id: Some(shared.run.run_id.clone()),
            query_id: id,
            answer,
        };
        pbrl::append_label(&shared.run.labels, &line)?;
        inner.history.push(line);
        Ok(json(StatusCode::OK, &shared.state_json(&mut inner)?))
    })
    .await;
    r.unwrap_or_else(|e| e)
}

async fn undo(State(s): State<Arc<Shared>>) -> Response {
    let r = blocking(&s, |shared| -> Result<Response, LabelError> {
        let mut inner = shared.lock();
        let Some(last) = inner.history.pop() else {
            return Ok(text(StatusCode::CONFLICT, "nothing to undo"));
        };
        if !pbrl::remove_label(&shared.run.labels, &last)? {
            return Ok(text(
                StatusCode::CONFLICT,
                format!(
                    "the answer to query {} is no longer in the labels file",
                    last.query_id
                ),
            ));
        }
        Ok(json(StatusCode::OK, &shared.state_json(&mut inner)?))
    })
    .await;
    r.unwrap_or_else(|e| e)
}

async fn not_found() -> Response {
    text(StatusCode::NOT_FOUND, "not found")
}

/// A random token: 32 hex digits from the operating system's generator.
fn new_token() -> String {
    use rand::RngExt;
    let bytes: [u8; 16] = rand::rng().random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The router of the page for `run` guarded by `token` (what [`serve`] runs; for tests).
fn router(run: RunInfo, token: String) -> Router {
    let shared = Arc::new(Shared {
        run,
        token,
        inner: Mutex::new(Inner {
            offset: 0,
            entries: Vec::new(),
            index: HashMap::new(),
            history: Vec::new(),
            media: HashMap::new(),
            media_order: VecDeque::new(),
        }),
    });
    Router::new()
        .route("/", get(page))
        .route("/state", get(state))
        .route("/media/{id}/{side}", get(media_route))
        .route("/label", post(label))
        .route("/undo", post(undo))
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(shared.clone(), check_token))
        .with_state(shared)
}

/// Serves the labeling page of the run in `args.run` until the process is stopped: prints
/// `battle label: http://ADDR:PORT/?t=TOKEN` (and what it serves) on stdout first.
pub fn run(args: &LabelArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let info = RunInfo::open(&args.run)?;
    if !info.labels.exists() {
        // The run creates nothing: an empty labels file lets the page start before the run.
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&info.labels)
            .with_context(|| format!("creating the labels file `{}`", info.labels.display()))?;
    }
    let token = new_token();
    let addr = SocketAddr::new(args.bind, args.port);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .context("starting the server's runtime")?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|source| LabelError::Serve { addr, source })?;
        let local = listener
            .local_addr()
            .map_err(|source| LabelError::Serve { addr, source })?;
        let host = match local.ip() {
            IpAddr::V6(ip) => format!("[{ip}]"),
            IpAddr::V4(ip) => ip.to_string(),
        };
        crate::emit_line(&format!(
            "battle label: run {} ({}, task {}, labels `{}`{}): open http://{host}:{}/?t={token}",
            info.run_id,
            info.command,
            info.task,
            info.labels.display(),
            if info.frames {
                ""
            } else {
                ", segments plotted"
            },
            local.port()
        ))?;
        if !info.wait {
            eprintln!(
                "battle label: warning: the run does not wait for labels (`teacher_wait = false`): \
                 a round takes only the answers given before it reads the file"
            );
        }
        axum::serve(listener, router(info, token))
            .await
            .map_err(|source| LabelError::Serve { addr, source })?;
        Ok::<(), anyhow::Error>(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_forms_are_parsed_strictly() {
        assert_eq!(
            parse_label_form(b"query_id=12&label=left"),
            Ok((12, Answer::Prefer0))
        );
        assert_eq!(
            parse_label_form(b"label=skip&query_id=0"),
            Ok((0, Answer::Skip))
        );
        for bad in [
            &b"query_id=x&label=left"[..],
            b"query_id=1&label=up",
            b"query_id=1",
            b"query_id=1&label=left&extra=1",
            b"query_id=1&query_id=2&label=left",
            b"\xff",
            b"garbage",
        ] {
            assert!(parse_label_form(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn tokens_are_random_and_checked() {
        let (a, b) = (new_token(), new_token());
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
        assert_eq!(token_of(Some("x=1&t=abc")), Some("abc"));
        assert_eq!(token_of(Some("x=1")), None);
        assert!(same("abc", "abc") && !same("abc", "abd") && !same("abc", "ab"));
    }

    #[test]
    fn a_run_dir_without_a_file_teacher_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        match RunInfo::open(dir.path()) {
            Err(LabelError::Config { path, .. }) => assert!(path.ends_with("config.toml")),
            other => panic!("{other:?}"),
        }
        let config = dir.path().join(crate::CONFIG_FILE);
        std::fs::write(
            &config,
            "task = \"pendulum\"\nseed = 0\nfeedback = 5\nteacher = \"scripted\"\n",
        )
        .unwrap();
        let e = RunInfo::open(dir.path()).unwrap_err();
        assert!(matches!(e, LabelError::NotFileTeacher { .. }), "{e}");
        assert!(e.to_string().contains("teacher_wait=true"), "{e}");
        std::fs::write(
            &config,
            "task = \"pendulum\"\nteacher = \"file:/x/l.jsonl\"\n",
        )
        .unwrap();
        let e = RunInfo::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("no `seed`"), "{e}");
        std::fs::write(
            &config,
            "task = \"drawer-open\"\nseed = 1\nfeedback = 5\nteacher = \"file:/x/l.jsonl\"\n\
             victim = \"/v\"\nscenario = \"custom\"\n[custom]\ntarget = [0.1, 0.6, 0.2]\n",
        )
        .unwrap();
        let info = RunInfo::open(dir.path()).unwrap();
        assert_eq!(info.command, "attack");
        assert!(info.frames);
        assert_eq!(info.attack_target, Some([0.1, 0.6, 0.2]));
        assert_eq!(info.pending, PathBuf::from("/x/l.jsonl.pending.jsonl"));
        // robust-train: the task and seed at the top, the attacker's teacher keys in `[attack]`.
        std::fs::write(
            &config,
            "task = \"faucet-open\"\nseed = 3\nadversary = \"battle\"\n[attack]\n\
             task = \"faucet-open\"\nseed = 0\nfeedback = 300\nteacher = \"file:/x/r.jsonl\"\n\
             teacher_wait = true\nscenario = \"custom\"\n[attack.custom]\ntarget = [0, 0.7, 0.1]\n",
        )
        .unwrap();
        let info = RunInfo::open(dir.path()).unwrap();
        assert_eq!(info.command, "robust-train");
        assert_eq!((info.task.as_str(), info.feedback), ("faucet-open", 300));
        assert_eq!(info.run_id, pbrl::run_id(dir.path(), 3));
        assert!(info.wait);
        assert_eq!(info.attack_target, Some([0.0, 0.7, 0.1]));
        assert_eq!(info.labels, PathBuf::from("/x/r.jsonl"));
    }
}
