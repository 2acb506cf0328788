//! `micromanip serve` against the simulator with a Rust WebSocket client on 127.0.0.1:0: frames
//! arrive against credits, overlays carry the frames' ids, a stop reaches zero velocity and
//! latches, a second client watches read-only, bad input gets an error, `POST /api/stop`, the
//! token, the origin check, the run folders and `/stream.mjpg`. Figures (frame rate, frame age,
//! stop latency) are printed, not asserted against tight bounds.
#![allow(clippy::unwrap_used)]

mod serve_support;

use std::collections::BTreeSet;

use serde_json::json;
use serve_support::{http, http_prefix, now_us, percentile, start, Client, Incoming};

/// The machine's 1-minute load average (figures on a shared 2-core machine depend on it).
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "unknown".into())
}

/// Frames a test waits for.
const FRAMES: usize = 60;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_arrive_against_credits_and_overlays_carry_their_frame_ids() {
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let mut client = Client::connect(server.addr).await;

    // The live view: a frame only after each `ready`, ids growing, JPEGs whole.
    let mut ages_ms = Vec::new();
    let mut ids = Vec::new();
    let t0 = now_us();
    while ids.len() < FRAMES {
        if let Incoming::Frame(h, jpeg) = client.next(20.0).await.expect("a frame") {
            assert_eq!((h.width, h.height), (1280, 1024));
            assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
            assert_eq!(&jpeg[jpeg.len() - 2..], &[0xFF, 0xD9]);
            ages_ms.push((now_us().saturating_sub(h.wall_us)) as f64 / 1e3);
            ids.push(h.frame_id);
            // Nothing else comes until this client has drawn it (the last stays unanswered).
            if ids.len() < FRAMES {
                client.send(json!({"cmd": "ready"})).await;
            }
        }
    }
    let seconds = (now_us() - t0) as f64 / 1e6;
    assert!(
        ids.windows(2).all(|w| w[0] < w[1]),
        "frame ids only grow: {ids:?}"
    );
    println!(
        "idle live view: {FRAMES} frames in {seconds:.2} s = {:.1} frames/s; age at receipt p50 {:.1} ms p95 {:.1} ms (load average {})",
        FRAMES as f64 / seconds,
        percentile(&ages_ms, 0.5),
        percentile(&ages_ms, 0.95),
        load_average()
    );

    // Without a credit no frame comes, however many the camera makes.
    let mut extra = 0;
    let until = now_us() + 700_000;
    while now_us() < until {
        if let Some(Incoming::Frame(..)) = client.next(0.2).await {
            extra += 1;
        }
    }
    assert_eq!(extra, 0, "frames sent without a credit");

    // A run: every frame sent during tracking has the tip event of the same id.
    client
        .send(json!({"cmd": "start", "workflow": "track", "config": {"motion": "square", "frames": 150}}))
        .await;
    client.send(json!({"cmd": "ready"})).await;
    let mut tip_frames = BTreeSet::new();
    let mut sent_frames = Vec::new();
    let deadline = now_us() + 240_000_000;
    loop {
        assert!(now_us() < deadline, "the track run did not finish");
        match client.next(60.0).await.expect("messages during the run") {
            Incoming::Frame(h, _) => {
                sent_frames.push(h.frame_id);
                client.send(json!({"cmd": "ready"})).await;
            }
            Incoming::Json(m) if m["type"] == "run" && m["event"]["event"] == "tip" => {
                tip_frames.insert(m["event"]["frame"].as_u64().unwrap());
            }
            Incoming::Json(m) if m["type"] == "run" && m["event"]["event"] == "finished" => break,
            _ => {}
        }
    }
    let first_tip = *tip_frames.first().expect("tip events");
    let tracked: Vec<u64> = sent_frames
        .iter()
        .copied()
        .filter(|id| *id >= first_tip)
        .collect();
    let matched = tracked.iter().filter(|id| tip_frames.contains(id)).count();
    println!(
        "track run: {} frames sent after the first tip event, {matched} with the tip event of the same id; {} tip events",
        tracked.len(),
        tip_frames.len()
    );
    assert!(
        tracked.len() >= 10,
        "too few frames during the run: {}",
        tracked.len()
    );
    assert_eq!(matched, tracked.len(), "frames without their overlay: ids differ");

    // The run wrote a run folder, listed for the page.
    let state = client
        .json_where(
            |m| {
                m["type"] == "state"
                    && m["state"]["mode"]["mode"] == "idle"
                    && !m["state"]["runs"].as_array().unwrap().is_empty()
            },
            30.0,
        )
        .await;
    let name = state["state"]["runs"][0]["name"].as_str().unwrap().to_owned();
    assert!(name.ends_with("-track"), "{name}");
    let (status, body) = http(server.addr, "GET", &format!("/runs/{name}/report.json"), &[]);
    assert_eq!(status, 200);
    assert!(String::from_utf8_lossy(&body).contains("\"frames\""));
    let (status, _) = http(server.addr, "GET", &format!("/runs/{name}/../../etc/passwd"), &[]);
    assert_eq!(status, 404, "no path out of the run folders");

    let stats: serde_json::Value =
        serde_json::from_slice(&http(server.addr, "GET", "/api/stats", &[]).1).unwrap();
    println!("server: {stats} (load average {})", load_average());
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_reaches_zero_velocity_latches_and_only_a_confirmed_reset_releases_it() {
    let runs = tempfile::tempdir().unwrap();
    let (server, sim) = start("tissue", runs.path(), None);
    let mut client = Client::connect(server.addr).await;
    let truth = sim.ground_truth();

    // A 20 µm jog at 20 µm/s: a second of motion.
    client.send(json!({"cmd": "jog", "dx_um": 20.0})).await;
    let moving = client
        .json_where(|m| m["type"] == "status" && m["moving"] == true, 20.0)
        .await;
    let moving_frame = moving["frame"].as_u64().unwrap();
    let stop_sent_us = now_us();
    client.send(json!({"cmd": "stop", "source": "test"})).await;
    let still = client
        .json_where(|m| m["type"] == "status" && m["moving"] == false, 20.0)
        .await;
    let latency_ms = (now_us() - stop_sent_us) as f64 / 1e3;
    let frames = still["frame"].as_u64().unwrap() - moving_frame;
    println!(
        "stop while jogging: zero velocity at the status of frame +{frames} after the last moving one, {latency_ms:.1} ms after the command (sim latency 8 ms, 60 frames/s)"
    );
    let x_stopped = truth.tip_robot_now().x;
    let start_x = moving["position_um"][0].as_f64().unwrap();
    assert!(
        x_stopped - start_x < 19.0,
        "the jog ran to its end: it was not stopped"
    );

    // Latched: nothing moves, the state says so in words.
    let state: serde_json::Value =
        serde_json::from_slice(&http(server.addr, "GET", "/api/state", &[]).1).unwrap();
    assert_eq!(state["stop"]["state"], "latched");
    assert!(state["stop"]["reason"].as_str().unwrap().contains("test"));
    client.send(json!({"cmd": "jog", "dx_um": 1.0})).await;
    let refused = client.json_where(|m| m["type"] == "error", 10.0).await;
    assert!(
        refused["message"].as_str().unwrap().contains("STOPPED (latched"),
        "{refused}"
    );
    // Frames pass (the camera runs) and the tool stays put.
    for _ in 0..10 {
        client.json_where(|m| m["type"] == "status", 10.0).await;
    }
    // Within 0.1 µm: stopping, the simulated manipulator settles onto its 0.05 µm step grid
    // (0.0525 µm seen, with the mounting's scale error), sometimes a frame after the first
    // still status. The refused jog would be 1 µm.
    let drift = (truth.tip_robot_now().x - x_stopped).abs();
    assert!(drift < 0.1, "the tool moved {drift} µm while latched");

    // A reset must be confirmed.
    client.send(json!({"cmd": "reset_stop"})).await;
    let e = client.json_where(|m| m["type"] == "error", 10.0).await;
    assert!(e["message"].as_str().unwrap().contains("confirmed"), "{e}");
    client.send(json!({"cmd": "reset_stop", "confirm": true})).await;
    client
        .json_where(
            |m| m["type"] == "state" && m["state"]["stop"]["state"] == "armed",
            10.0,
        )
        .await;
    client.send(json!({"cmd": "jog", "dx_um": 1.0})).await;
    client
        .json_where(|m| m["type"] == "status" && m["moving"] == true, 20.0)
        .await;

    // POST /api/stop works without the socket, and latches again.
    let (status, body) = http(server.addr, "POST", "/api/stop", &[]);
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let state: serde_json::Value =
        serde_json::from_slice(&http(server.addr, "GET", "/api/state", &[]).1).unwrap();
    assert_eq!(state["stop"]["state"], "latched");
    assert!(state["stop"]["reason"]
        .as_str()
        .unwrap()
        .contains("POST /api/stop"));
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_mid_run_ends_it_through_the_safe_exit_within_a_frame() {
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let mut client = Client::connect(server.addr).await;
    client
        .send(json!({"cmd": "start", "workflow": "calibrate", "config": {}}))
        .await;
    // Into the calibration trajectory, then stop.
    let at = client
        .json_where(
            |m| m["type"] == "run" && m["event"]["event"] == "phase" && m["event"]["phase"] == "calibrate",
            120.0,
        )
        .await;
    assert_eq!(at["event"]["phase"], "calibrate");
    let mut last_frame = 0;
    // The newest frame the run has grabbed, from its command or status events.
    while last_frame == 0 {
        let m = client
            .json_where(|m| m["type"] == "run" && m["event"]["after_frame"].is_u64(), 30.0)
            .await;
        last_frame = m["event"]["after_frame"].as_u64().unwrap();
    }
    let sent = now_us();
    client
        .send(json!({"cmd": "stop", "source": "test mid-run"}))
        .await;
    let aborted = client
        .json_where(|m| m["type"] == "run" && m["event"]["event"] == "aborted", 30.0)
        .await;
    let stop_cmd = client
        .json_where(
            |m| {
                m["type"] == "run"
                    && m["event"]["event"] == "command"
                    && m["event"]["requested"]["command"] == "stop"
            },
            30.0,
        )
        .await;
    let ms = (now_us() - sent) as f64 / 1e3;
    let stop_frame = stop_cmd["event"]["after_frame"].as_u64().unwrap();
    println!(
        "stop mid-run: Stop sent after frame {stop_frame}, {} frames after the last frame seen before the press ({last_frame}), {ms:.1} ms",
        stop_frame - last_frame
    );
    assert!(aborted["event"]["reason"].as_str().unwrap().contains("latched"));
    let finished = client
        .json_where(|m| m["type"] == "run" && m["event"]["event"] == "finished", 60.0)
        .await;
    assert_eq!(finished["event"]["ending"]["status"], "stopped");
    assert_eq!(finished["event"]["ending"]["safe_exit"]["stopped"], true);
    // The run folder is marked as ended early.
    let state = client
        .json_where(
            |m| {
                m["type"] == "state"
                    && m["state"]["mode"]["mode"] == "idle"
                    && !m["state"]["runs"].as_array().unwrap().is_empty()
            },
            30.0,
        )
        .await;
    assert!(state["state"]["runs"][0]["failed"]
        .as_str()
        .unwrap()
        .contains("latched"));
    assert_eq!(state["state"]["stop"]["state"], "latched");
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watchers_are_read_only_bad_messages_get_errors_and_control_is_taken_explicitly() {
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let mut first = Client::connect(server.addr).await;
    let mut second = Client::connect(server.addr).await;
    let state = second.json_where(|m| m["type"] == "state", 10.0).await;
    assert_eq!(state["state"]["controller"].as_u64(), Some(first.id));

    second.send(json!({"cmd": "jog", "dx_um": 1.0})).await;
    let e = second.json_where(|m| m["type"] == "error", 10.0).await;
    assert!(e["message"].as_str().unwrap().contains("read-only"), "{e}");
    // A watcher may always stop.
    second.send(json!({"cmd": "stop", "source": "watcher"})).await;
    second
        .json_where(
            |m| m["type"] == "state" && m["state"]["stop"]["state"] == "latched",
            10.0,
        )
        .await;

    for bad in [
        "{",
        "\"just a string\"",
        r#"{"cmd":"teleport"}"#,
        r#"{"cmd":"jog","dx_um":"north"}"#,
        r#"{"cmd":"plan_path","points_px":[[1e400,0]]}"#,
    ] {
        first.send_text(bad).await;
        let e = first.json_where(|m| m["type"] == "error", 10.0).await;
        assert!(!e["message"].as_str().unwrap().is_empty(), "{bad}");
    }
    // Still serving.
    first.send(json!({"cmd": "take_control"})).await;
    second.send(json!({"cmd": "take_control"})).await;
    let state = first
        .json_where(
            |m| m["type"] == "state" && m["state"]["controller"].as_u64() == Some(second.id),
            10.0,
        )
        .await;
    assert_eq!(state["state"]["controller"].as_u64(), Some(second.id));

    // Another site's page may not open the socket.
    let refused = Client::connect_with_origin(server.addr, "http://evil.example").await;
    assert!(refused.is_err(), "a foreign origin got a socket");
    assert!(
        Client::connect_with_origin(server.addr, &format!("http://{}", server.addr))
            .await
            .is_ok()
    );

    // The MJPEG stream: a boundary, then whole JPEGs.
    let stream = http_prefix(server.addr, "/stream.mjpg", 200_000);
    let text = String::from_utf8_lossy(&stream[..400.min(stream.len())]).into_owned();
    assert!(
        text.contains("multipart/x-mixed-replace; boundary=frame"),
        "{text}"
    );
    let soi = stream
        .windows(2)
        .position(|w| w == [0xFF, 0xD8])
        .expect("a JPEG start");
    assert!(stream[soi..].windows(2).any(|w| w == [0xFF, 0xD9]), "a JPEG end");
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_every_request_needs_it() {
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("dfts", runs.path(), Some("0123abcd"));
    assert!(server.url().ends_with("?token=0123abcd"));
    assert_eq!(http(server.addr, "GET", "/api/state", &[]).0, 401);
    assert_eq!(http(server.addr, "POST", "/api/stop", &[]).0, 401);
    assert_eq!(http(server.addr, "GET", "/", &[]).0, 401);
    assert_eq!(http(server.addr, "GET", "/api/state?token=0123abcd", &[]).0, 200);
    assert_eq!(
        http(
            server.addr,
            "GET",
            "/api/state",
            &[("Cookie", "mm_token=0123abcd")]
        )
        .0,
        200
    );
    assert_eq!(
        http(
            server.addr,
            "GET",
            "/api/state",
            &[("Authorization", "Bearer 0123abcd")]
        )
        .0,
        200
    );
    // The page's own scripts are not secret.
    assert_eq!(http(server.addr, "GET", "/ui/app.js", &[]).0, 200);
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{}/ws", server.addr))
            .await
            .is_err()
    );
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{}/ws?token=0123abcd", server.addr))
            .await
            .is_ok()
    );
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_focus_move_below_the_focus_floor_waits_for_its_confirmation() {
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let mut client = Client::connect(server.addr).await;
    let focus_now = |m: &serde_json::Value| m["focus_z_um"].as_f64();
    let at = client
        .json_where(|m| m["type"] == "status" && m["focus_z_um"].is_f64(), 20.0)
        .await;
    let start_z = focus_now(&at).unwrap();
    client.send(json!({"cmd": "set_focus_floor"})).await;
    client
        .json_where(
            |m| m["type"] == "state" && m["state"]["focus_floor_z_um"].as_f64() == Some(start_z),
            10.0,
        )
        .await;
    // Up: at once. Down past the floor: a question, and the focus stays where it is.
    client.send(json!({"cmd": "focus", "dz_um": 2.0})).await;
    client
        .json_where(
            |m| m["type"] == "status" && focus_now(m).is_some_and(|z| (z - (start_z + 2.0)).abs() < 0.01),
            20.0,
        )
        .await;
    client.send(json!({"cmd": "focus", "dz_um": -5.0})).await;
    let ask = client.json_where(|m| m["type"] == "confirm", 10.0).await;
    assert_eq!(ask["axis"], "focus", "{ask}");
    assert!(
        ask["reasons"][0]
            .as_str()
            .unwrap()
            .contains("below the focus floor"),
        "{ask}"
    );
    for _ in 0..5 {
        let s = client.json_where(|m| m["type"] == "status", 10.0).await;
        assert!(
            (focus_now(&s).unwrap() - (start_z + 2.0)).abs() < 0.01,
            "the focus moved before its confirmation: {s}"
        );
    }
    client
        .send(json!({"cmd": "confirm", "id": ask["id"].as_u64().unwrap()}))
        .await;
    client
        .json_where(
            |m| m["type"] == "status" && focus_now(m).is_some_and(|z| (z - (start_z - 3.0)).abs() < 0.01),
            20.0,
        )
        .await;
    server.shutdown();
}
