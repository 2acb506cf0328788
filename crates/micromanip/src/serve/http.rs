//! The HTTP side: the page and its files, one WebSocket per client (`/ws`), `POST /api/stop`,
//! the state and the live figures as JSON, the finished run folders, `/stream.mjpg`.
//!
//! ## Security
//! On a loopback address nothing else can reach the server. On any other address every request
//! but the page's own static files needs the token printed at start (`?token=`, which the page
//! keeps as a same-site cookie, or `Authorization: Bearer`), as Jupyter does. A WebSocket whose
//! `Origin` is not this server's own is refused, so another site open in the same browser cannot
//! drive the rig. Run folders are served by name from the runs folder only: no path leaves it.

use std::convert::Infallible;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as UrlPath, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use serde_json::json;
use tokio::sync::broadcast::error::RecvError;

use super::assets;
use super::credit::Credit;
use super::hub::{Direct, Hub};
use super::protocol::ClientMsg;
use super::worker::{list_runs, WorkerCmd};

/// The controlling client counts as gone when nothing came from it for this long during a
/// manual move (the page sends a heartbeat every 250 ms; a hidden tab's timers slow to 1 s).
pub const DEADMAN: Duration = Duration::from_millis(3000);
/// How often a session checks the heartbeat.
const DEADMAN_CHECK: Duration = Duration::from_millis(250);
/// The largest message a client may send (a drawn path of a few thousand points), bytes.
const MAX_CLIENT_MESSAGE: usize = 256 * 1024;
/// The cookie that keeps the token.
const TOKEN_COOKIE: &str = "mm_token";

/// What the handlers share.
#[derive(Clone, Debug)]
pub struct AppState {
    /// The hub.
    pub hub: Arc<Hub>,
    /// The token every request needs, on a non-loopback address.
    pub token: Option<Arc<str>>,
    /// Where run folders are.
    pub runs_dir: PathBuf,
}

/// The server's routes.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/ui/{*file}", get(asset))
        .route("/ws", get(websocket))
        .route("/api/stop", post(api_stop))
        .route("/api/state", get(api_state))
        .route("/api/stats", get(api_stats))
        .route("/api/runs", get(api_runs))
        .route("/api/truth/grooves.png", get(grooves))
        .route("/stream.mjpg", get(mjpeg))
        .route("/runs/{name}/{*file}", get(run_file))
        .with_state(state)
}

/// Compares in time independent of where the strings differ.
fn same_secret(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn query_value<'a>(uri: &'a Uri, key: &str) -> Option<&'a str> {
    uri.query()?
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == key)
        .map(|(_, v)| v)
}

fn cookie_value<'a>(headers: &'a HeaderMap, key: &str) -> Option<&'a str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == key)
        .map(|(_, v)| v)
}

/// Whether the request carries the token (always true without one).
fn authorized(state: &AppState, headers: &HeaderMap, uri: &Uri) -> bool {
    let Some(token) = state.token.as_deref() else {
        return true;
    };
    let bearer = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    [
        query_value(uri, "token"),
        cookie_value(headers, TOKEN_COOKIE),
        bearer,
    ]
    .into_iter()
    .flatten()
    .any(|given| same_secret(given, token))
}

fn unauthorized() -> Response {
    (
        StatusCode::UNAUTHORIZED,
        [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
        "this micromanip server listens beyond this machine and needs its token: open the URL \
         printed when it started (…/?token=…)\n",
    )
        .into_response()
}

/// Whether a WebSocket's `Origin` is this server's own (absent: not a browser, allowed).
pub fn origin_allowed(headers: &HeaderMap) -> bool {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return true;
    };
    let (Ok(origin), Some(host)) = (
        origin.to_str(),
        headers.get(header::HOST).and_then(|h| h.to_str().ok()),
    ) else {
        return false;
    };
    origin == format!("http://{host}") || origin == format!("https://{host}")
}

async fn index(State(state): State<AppState>, headers: HeaderMap, uri: Uri) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    let mut response = (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        assets::INDEX_HTML,
    )
        .into_response();
    if let (Some(token), Some(_)) = (state.token.as_deref(), query_value(&uri, "token")) {
        // Keep the token for the page's own requests (images of a report, the socket).
        if let Ok(v) = HeaderValue::from_str(&format!(
            "{TOKEN_COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/"
        )) {
            response.headers_mut().insert(header::SET_COOKIE, v);
        }
    }
    response
}

async fn asset(UrlPath(file): UrlPath<String>) -> Response {
    match assets::get(&file) {
        Some((content_type, body)) => (
            [
                (header::CONTENT_TYPE, content_type),
                (header::CACHE_CONTROL, "no-cache"),
            ],
            body,
        )
            .into_response(),
        None => (StatusCode::NOT_FOUND, "no such file of the page\n").into_response(),
    }
}

async fn api_state(State(state): State<AppState>, headers: HeaderMap, uri: Uri) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    json_response(&serde_json::to_value(state.hub.snapshot()).unwrap_or_default())
}

async fn api_stats(State(state): State<AppState>, headers: HeaderMap, uri: Uri) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    json_response(&serde_json::to_value(state.hub.stats()).unwrap_or_default())
}

async fn api_runs(State(state): State<AppState>, headers: HeaderMap, uri: Uri) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    json_response(&serde_json::to_value(list_runs(&state.runs_dir)).unwrap_or_default())
}

fn json_response(value: &serde_json::Value) -> Response {
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        value.to_string(),
    )
        .into_response()
}

/// STOP ALL MOTION (software): trips the latch at once (a running workflow sees it at its next
/// frame and takes its safe exit), then tells the worker to stop a manual move.
pub fn stop_all(hub: &Hub, reason: &str) {
    let was_armed = hub.safety().stop(reason);
    hub.to_worker(WorkerCmd::StopNow);
    if was_armed {
        hub.log(
            "warning",
            &format!("STOP ALL MOTION: {reason}; latched until a deliberate reset"),
        );
    }
    hub.publish_state();
}

async fn api_stop(State(state): State<AppState>, headers: HeaderMap, uri: Uri) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    stop_all(&state.hub, "POST /api/stop");
    json_response(&json!({"stopped": true, "stop": state.hub.safety().state()}))
}

async fn grooves(State(state): State<AppState>, headers: HeaderMap, uri: Uri) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    let hub = state.hub.clone();
    let png = tokio::task::spawn_blocking(move || groove_png(&hub)).await;
    match png {
        Ok(Some(bytes)) => (
            [
                (header::CONTENT_TYPE, "image/png"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            bytes,
        )
            .into_response(),
        _ => (StatusCode::NOT_FOUND, "no ground truth on this rig\n").into_response(),
    }
}

/// The simulator's grooves so far as a translucent PNG (ground truth, for the overlay).
fn groove_png(hub: &Hub) -> Option<Vec<u8>> {
    use image::ImageEncoder;
    let truth = hub.truth()?;
    let s = hub.snapshot();
    let coverage = truth.groove_coverage();
    if coverage.len() != (s.width as usize) * (s.height as usize) {
        return None;
    }
    let mut rgba = Vec::with_capacity(coverage.len() * 4);
    for c in coverage {
        let alpha = (255.0 * c.clamp(0.0, 1.0)).round() as u8;
        rgba.extend_from_slice(&[0, 200, 255, alpha]);
    }
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&rgba, s.width, s.height, image::ExtendedColorType::Rgba8)
        .ok()?;
    Some(out)
}

/// Keeps the MJPEG count while a stream is open.
struct MjpegViewer(Arc<Hub>);

impl Drop for MjpegViewer {
    fn drop(&mut self) {
        self.0.set_mjpeg(false);
    }
}

async fn mjpeg(State(state): State<AppState>, headers: HeaderMap, uri: Uri) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    state.hub.set_mjpeg(true);
    let viewer = MjpegViewer(state.hub.clone());
    let frames = state.hub.frames();
    let stream =
        futures_util::stream::unfold((frames, viewer, true), |(mut frames, viewer, first)| async move {
            loop {
                frames.changed().await.ok()?;
                let Some(frame) = frames.borrow_and_update().clone() else {
                    continue;
                };
                let jpeg = frame.jpeg();
                let mut part = Vec::with_capacity(jpeg.len() + 128);
                if first {
                    part.extend_from_slice(b"--frame\r\n");
                }
                part.extend_from_slice(
                    format!(
                        "Content-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n",
                        jpeg.len()
                    )
                    .as_bytes(),
                );
                part.extend_from_slice(&jpeg);
                // The closing boundary right after the part: a browser shows a part when the next
                // boundary arrives, so waiting for the next frame would show each one a frame late.
                part.extend_from_slice(b"\r\n--frame\r\n");
                return Some((Ok::<_, Infallible>(Bytes::from(part)), (frames, viewer, false)));
            }
        });
    (
        [
            (header::CONTENT_TYPE, "multipart/x-mixed-replace; boundary=frame"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        Body::from_stream(stream),
    )
        .into_response()
}

/// Whether a run folder's name is one the server made (no separators, no dot first).
fn safe_name(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// The file `file` of run folder `name` under `runs_dir`, if it lies inside that folder.
pub fn resolve_run_file(runs_dir: &Path, name: &str, file: &str) -> Option<PathBuf> {
    if !safe_name(name) || file.is_empty() || file.starts_with('/') {
        return None;
    }
    if !file.split('/').all(safe_name) {
        return None;
    }
    let folder = std::fs::canonicalize(runs_dir.join(name)).ok()?;
    let runs = std::fs::canonicalize(runs_dir).ok()?;
    let path = std::fs::canonicalize(folder.join(file)).ok()?;
    // Symbolic links out of the folder are refused too.
    (folder.starts_with(&runs) && path.starts_with(&folder) && path.is_file()).then_some(path)
}

fn content_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "json" => "application/json",
        "csv" => "text/csv; charset=utf-8",
        "png" => "image/png",
        "jpg" | "jpeg" => "image/jpeg",
        "svg" => "image/svg+xml",
        "md" | "toml" | "txt" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

async fn run_file(
    State(state): State<AppState>,
    headers: HeaderMap,
    uri: Uri,
    UrlPath((name, file)): UrlPath<(String, String)>,
) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    let Some(path) = resolve_run_file(&state.runs_dir, &name, &file) else {
        return (StatusCode::NOT_FOUND, "no such file in the run folders\n").into_response();
    };
    match tokio::fs::read(&path).await {
        Ok(bytes) => (
            [
                (header::CONTENT_TYPE, content_type(&path)),
                (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            ],
            bytes,
        )
            .into_response(),
        Err(_) => (StatusCode::NOT_FOUND, "cannot read that file\n").into_response(),
    }
}

async fn websocket(
    State(state): State<AppState>,
    headers: HeaderMap,
    uri: Uri,
    upgrade: WebSocketUpgrade,
) -> Response {
    if !authorized(&state, &headers, &uri) {
        return unauthorized();
    }
    if !origin_allowed(&headers) {
        return (
            StatusCode::FORBIDDEN,
            "this WebSocket belongs to the micromanip page served from this address; other origins are refused\n",
        )
            .into_response();
    }
    let hub = state.hub.clone();
    upgrade
        .max_message_size(MAX_CLIENT_MESSAGE)
        .on_upgrade(move |socket| session(socket, hub))
}

/// One client's socket: frames against credits, the event stream, its commands.
async fn session(mut socket: WebSocket, hub: Arc<Hub>) {
    let super::hub::Joined {
        id,
        mut direct,
        mut events,
        mut frames,
    } = hub.join();
    let mut credit = Credit::new();
    let hello = json!({"type": "hello", "client": id});
    let mut ok = socket.send(Message::Text(hello.to_string().into())).await.is_ok()
        && socket
            .send(Message::Text(hub.state_message().to_string().into()))
            .await
            .is_ok();
    if let Some(labels) = hub.labels() {
        ok = ok && socket.send(Message::Binary(labels)).await.is_ok();
    }
    let mut last_heard = tokio::time::Instant::now();
    let mut deadman_told = false;
    let mut deadman = tokio::time::interval(DEADMAN_CHECK);
    while ok {
        tokio::select! {
            incoming = socket.recv() => match incoming {
                Some(Ok(Message::Text(text))) => {
                    last_heard = tokio::time::Instant::now();
                    deadman_told = false;
                    if let Some(reply) = command(&hub, id, &mut credit, text.as_str()) {
                        ok = socket.send(Message::Text(reply.to_string().into())).await.is_ok();
                    }
                    if ok && credit.has_credit() {
                        ok = send_newest(&mut socket, &hub, &mut frames, &mut credit).await;
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    let e = json!({"type": "error", "message": "binary messages are not commands; send JSON text"});
                    ok = socket.send(Message::Text(e.to_string().into())).await.is_ok();
                }
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => last_heard = tokio::time::Instant::now(),
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => break,
            },
            Some(out) = direct.recv() => {
                let message = match out {
                    Direct::Text(t) => Message::Text(t.as_ref().into()),
                    Direct::Binary(b) => Message::Binary(b),
                };
                ok = socket.send(message).await.is_ok();
            }
            event = events.recv() => match event {
                Ok(text) => ok = socket.send(Message::Text(text.as_ref().into())).await.is_ok(),
                Err(RecvError::Lagged(missed)) => {
                    let m = json!({"type": "lagged", "missed": missed});
                    ok = socket.send(Message::Text(m.to_string().into())).await.is_ok();
                }
                Err(RecvError::Closed) => break,
            },
            changed = frames.changed() => {
                if changed.is_err() {
                    break;
                }
                ok = send_newest(&mut socket, &hub, &mut frames, &mut credit).await;
            }
            _ = deadman.tick() => {
                if !deadman_told && hub.controls(id) && last_heard.elapsed() > DEADMAN {
                    deadman_told = true;
                    hub.to_worker(WorkerCmd::ControllerLost { client: id });
                }
            }
        }
    }
    if hub.leave(id, credit.has_credit()) {
        hub.to_worker(WorkerCmd::ControllerLost { client: id });
    }
}

/// Sends the newest frame if the client has a credit for it.
async fn send_newest(
    socket: &mut WebSocket,
    hub: &Hub,
    frames: &mut tokio::sync::watch::Receiver<Option<Arc<super::hub::EncodedFrame>>>,
    credit: &mut Credit,
) -> bool {
    let newest = frames.borrow_and_update().clone();
    match newest {
        Some(frame) if credit.take(frame.header.frame_id) => {
            hub.set_hungry(false);
            socket.send(Message::Binary(frame.message.clone())).await.is_ok()
        }
        _ => true,
    }
}

/// One text command from client `id`: handled here when it needs no rig (credit, control, stop,
/// reset, cancel), else handed to the worker. Returns a reply for the client, if any.
fn command(hub: &Hub, id: u64, credit: &mut Credit, text: &str) -> Option<serde_json::Value> {
    let msg = match ClientMsg::parse(text) {
        Ok(m) => m,
        Err(e) => return Some(json!({"type": "error", "message": e})),
    };
    let error = |m: String| Some(json!({"type": "error", "message": m}));
    match msg {
        ClientMsg::Ready => {
            if !credit.has_credit() {
                credit.grant();
                hub.set_hungry(true);
            }
            None
        }
        ClientMsg::Ping => None,
        ClientMsg::TakeControl => {
            hub.take_control(id);
            hub.log("info", &format!("client {id} took control"));
            None
        }
        ClientMsg::Stop { source } => {
            let source = source.unwrap_or_else(|| "STOP".into());
            stop_all(hub, &format!("{source} on page {id}"));
            None
        }
        msg if !hub.controls(id) => error(format!(
            "this page only watches (read-only); press \"Take control\" first ({} refused)",
            command_name(&msg)
        )),
        ClientMsg::ResetStop { confirm } => {
            match hub.safety().reset(confirm, hub.is_running(), hub.is_moving()) {
                Ok(()) => {
                    hub.log(
                        "info",
                        &format!("page {id} reset the software stop: motion allowed again"),
                    );
                    hub.publish_state();
                    None
                }
                Err(e) => error(format!("the stop stays latched: {e}")),
            }
        }
        ClientMsg::Cancel => {
            if hub.cancel_run(&format!("cancelled on page {id}")) {
                None
            } else {
                error("no run to cancel".into())
            }
        }
        msg if hub.is_running() => error(format!(
            "a run is going: stop or cancel it first ({} refused)",
            command_name(&msg)
        )),
        msg => {
            if hub.to_worker(WorkerCmd::Client { client: id, msg }) {
                None
            } else {
                error("the rig's thread has ended; restart the server".into())
            }
        }
    }
}

fn command_name(msg: &ClientMsg) -> &'static str {
    match msg {
        ClientMsg::Ready => "ready",
        ClientMsg::Ping => "ping",
        ClientMsg::TakeControl => "take_control",
        ClientMsg::Stop { .. } => "stop",
        ClientMsg::ResetStop { .. } => "reset_stop",
        ClientMsg::Cancel => "cancel",
        ClientMsg::Jog { .. } => "jog",
        ClientMsg::MoveTipTo { .. } => "move_tip_to",
        ClientMsg::Focus { .. } => "focus",
        ClientMsg::SetFloor => "set_floor",
        ClientMsg::Confirm { .. } => "confirm",
        ClientMsg::Segment => "segment",
        ClientMsg::ToggleCell { .. } => "toggle_cell",
        ClientMsg::ClearCells => "clear_cells",
        ClientMsg::PlanPath { .. } => "plan_path",
        ClientMsg::Start { .. } => "start",
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn run_files_never_leave_their_folder() {
        let dir = tempfile::tempdir().unwrap();
        let runs = dir.path().join("runs");
        std::fs::create_dir_all(runs.join("20261222-1-dissect")).unwrap();
        std::fs::write(runs.join("20261222-1-dissect/report.html"), "<html>").unwrap();
        std::fs::write(dir.path().join("secret.txt"), "no").unwrap();
        assert!(resolve_run_file(&runs, "20261222-1-dissect", "report.html").is_some());
        for (name, file) in [
            ("..", "secret.txt"),
            ("20261222-1-dissect", "../../secret.txt"),
            ("20261222-1-dissect", "/etc/passwd"),
            ("20261222-1-dissect", "..%2f..%2fsecret.txt"),
            (".hidden", "x"),
            ("20261222-1-dissect", "missing.html"),
            ("20261222-1-dissect", ""),
        ] {
            assert!(resolve_run_file(&runs, name, file).is_none(), "{name}/{file}");
        }
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(
                dir.path().join("secret.txt"),
                runs.join("20261222-1-dissect/link.txt"),
            )
            .unwrap();
            assert!(
                resolve_run_file(&runs, "20261222-1-dissect", "link.txt").is_none(),
                "a link out"
            );
        }
    }

    #[test]
    fn tokens_come_from_the_query_the_cookie_or_the_header() {
        let state = AppState {
            hub: Hub::new(
                super::super::initial_snapshot_for_tests(),
                super::super::safety::Safety::new(mm_workflow::StopLatch::new()),
                None,
            ),
            token: Some(Arc::from("abc123")),
            runs_dir: PathBuf::from("."),
        };
        let none = HeaderMap::new();
        let uri: Uri = "/api/state".parse().unwrap();
        assert!(!authorized(&state, &none, &uri));
        assert!(authorized(
            &state,
            &none,
            &"/api/state?x=1&token=abc123".parse().unwrap()
        ));
        assert!(!authorized(
            &state,
            &none,
            &"/api/state?token=abc124".parse().unwrap()
        ));
        let mut cookie = HeaderMap::new();
        cookie.insert(header::COOKIE, HeaderValue::from_static("a=b; mm_token=abc123"));
        assert!(authorized(&state, &cookie, &uri));
        let mut bearer = HeaderMap::new();
        bearer.insert(header::AUTHORIZATION, HeaderValue::from_static("Bearer abc123"));
        assert!(authorized(&state, &bearer, &uri));
        let open = AppState { token: None, ..state };
        assert!(authorized(&open, &none, &uri));
    }

    #[test]
    fn only_the_servers_own_origin_may_open_the_socket() {
        let mut h = HeaderMap::new();
        assert!(origin_allowed(&h), "no Origin: not a browser");
        h.insert(header::HOST, HeaderValue::from_static("127.0.0.1:8787"));
        h.insert(header::ORIGIN, HeaderValue::from_static("http://127.0.0.1:8787"));
        assert!(origin_allowed(&h));
        h.insert(header::ORIGIN, HeaderValue::from_static("http://evil.example"));
        assert!(!origin_allowed(&h));
        h.remove(header::HOST);
        h.insert(header::ORIGIN, HeaderValue::from_static("http://127.0.0.1:8787"));
        assert!(!origin_allowed(&h), "an Origin without a Host");
    }
}
