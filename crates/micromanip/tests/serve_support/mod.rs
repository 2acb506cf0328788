//! What the serve tests share: a server on the simulator at 127.0.0.1:0, a WebSocket client
//! that speaks the page's protocol, and a bare HTTP/1.1 request.
#![allow(dead_code, clippy::unwrap_used)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use micromanip::cli::SceneArgs;
use micromanip::serve::protocol::FrameHeader;
use micromanip::serve::{sim_setup, ServeOptions, Server};
use mm_sim::Simulator;
use serde_json::Value;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

/// A duration of `seconds` (finite, non-negative in these tests).
fn secs(seconds: f64) -> Duration {
    Duration::from_nanos((seconds.max(0.0) * 1e9) as u64)
}

/// A server on the simulator's `scene` (seed 7), run folders in `runs`.
pub fn start(scene: &str, runs: &Path, token: Option<&str>) -> (Server, Simulator) {
    let args = SceneArgs {
        scene: mm_sim::Scene::from_name(scene).unwrap().into(),
        seed: 7,
        config: None,
    };
    let (rig, sim, setup) = sim_setup(&args, runs.to_path_buf()).unwrap();
    let server = Server::start(
        rig,
        setup,
        ServeOptions {
            listen: "127.0.0.1:0".parse().unwrap(),
            runs_dir: runs.to_path_buf(),
            token: token.map(str::to_owned),
        },
    )
    .unwrap();
    (server, sim)
}

/// One message from the server.
#[derive(Debug)]
pub enum Incoming {
    /// A frame: its header and JPEG size.
    Frame(FrameHeader, Vec<u8>),
    /// A label image message.
    Labels(Vec<u8>),
    /// JSON.
    Json(Value),
}

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A client of `/ws`.
pub struct Client {
    socket: Socket,
    /// Its id (from `hello`).
    pub id: u64,
}

impl Client {
    /// Connects and waits for `hello`.
    pub async fn connect(addr: SocketAddr) -> Client {
        let (socket, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
            .await
            .unwrap();
        let mut client = Client { socket, id: 0 };
        let hello = client.json_where(|m| m["type"] == "hello", 10.0).await;
        client.id = hello["client"].as_u64().unwrap();
        client
    }

    /// Tries to connect with this `Origin`.
    pub async fn connect_with_origin(addr: SocketAddr, origin: &str) -> Result<(), String> {
        let mut request = format!("ws://{addr}/ws").into_client_request().unwrap();
        request.headers_mut().insert("Origin", origin.parse().unwrap());
        tokio_tungstenite::connect_async(request)
            .await
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    /// Sends a JSON command.
    pub async fn send(&mut self, command: Value) {
        self.socket
            .send(Message::Text(command.to_string().into()))
            .await
            .unwrap();
    }

    /// Sends raw text.
    pub async fn send_text(&mut self, text: &str) {
        self.socket.send(Message::Text(text.into())).await.unwrap();
    }

    /// The next message, or None after `timeout_s`.
    pub async fn next(&mut self, timeout_s: f64) -> Option<Incoming> {
        loop {
            let m = tokio::time::timeout(secs(timeout_s), self.socket.next())
                .await
                .ok()??
                .ok()?;
            match m {
                Message::Binary(b) if b.first() == Some(&b'F') => {
                    let (header, jpeg) = FrameHeader::read(&b).unwrap();
                    return Some(Incoming::Frame(header, jpeg.to_vec()));
                }
                Message::Binary(b) => return Some(Incoming::Labels(b.to_vec())),
                Message::Text(t) => return Some(Incoming::Json(serde_json::from_str(t.as_str()).unwrap())),
                _ => continue,
            }
        }
    }

    /// Skips messages (answering frames with `ready`) until a JSON one matches.
    pub async fn json_where(&mut self, matches: impl Fn(&Value) -> bool, timeout_s: f64) -> Value {
        let deadline = tokio::time::Instant::now() + secs(timeout_s);
        loop {
            let left = deadline
                .saturating_duration_since(tokio::time::Instant::now())
                .as_secs_f64();
            assert!(left > 0.0, "no matching message within {timeout_s} s");
            match self.next(left).await {
                Some(Incoming::Json(v)) if matches(&v) => return v,
                Some(Incoming::Frame(..)) => self.send(serde_json::json!({"cmd": "ready"})).await,
                Some(_) => {}
                None => panic!("no matching message within {timeout_s} s"),
            }
        }
    }
}

/// A bare HTTP/1.1 request: (status, body).
pub fn http(addr: SocketAddr, method: &str, path: &str, headers: &[(&str, &str)]) -> (u16, Vec<u8>) {
    let mut stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut request =
        format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: 0\r\n");
    for (k, v) in headers {
        request.push_str(&format!("{k}: {v}\r\n"));
    }
    request.push_str("\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    let mut response = Vec::new();
    let _ = stream.read_to_end(&mut response);
    let text = String::from_utf8_lossy(&response);
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let body_at = response
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .map_or(response.len(), |p| p + 4);
    (status, response[body_at..].to_vec())
}

/// The first `limit` bytes of a streaming response (MJPEG).
pub fn http_prefix(addr: SocketAddr, path: &str, limit: usize) -> Vec<u8> {
    let mut stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let request = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    let mut out = vec![0u8; 0];
    let mut buf = [0u8; 65536];
    while out.len() < limit {
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => out.extend_from_slice(&buf[..n]),
        }
    }
    out
}

/// Percentile `q` (0..=1) of `values`.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Microseconds since the Unix epoch (as the server stamps frames).
pub fn now_us() -> u64 {
    micromanip::serve::wall_clock_us()
}
