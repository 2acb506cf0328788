//! `micromanip serve --rig` over the Sensapex protocol fake: the rig file names the simulator's
//! camera and the Sensapex driver at the address of a fake this test runs on loopback UDP
//! (what `micromanip devices fake sensapex` serves), on the wall clock. A WebSocket client
//! checks that frames of the rig's camera arrive, that a jog reaches the device as a
//! `GOTO_POS`, and that the page's stop reaches it as an SMCP `STOP` (the fake's axes come to
//! rest short of the jog's end), latches, and that nothing more is sent to the device while
//! latched. Figures are printed, not asserted against tight bounds.
#![allow(clippy::unwrap_used)]

mod serve_support;

use std::path::Path;

use micromanip::serve::{rig_file_setup, ServeOptions, Server};
use mm_drivers::fake::sensapex::{SensapexFake, SensapexFakeConfig};
use mm_drivers::smcp::msg;
use mm_drivers::time::FakeTime;
use serde_json::json;
use serve_support::{http, now_us, Client, Incoming};

/// A rig file: the simulator's small tissue scene, the Sensapex driver at `address`.
fn write_rig_file(dir: &Path, address: std::net::SocketAddr) -> std::path::PathBuf {
    let small = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rigs/small-tissue.toml");
    let text = format!(
        "name = \"served Sensapex rig\"\n\n[camera]\nkind = \"sim\"\nscene = \"tissue\"\nseed = 7\nconfig = {small:?}\n\n\
         [manipulator]\nkind = \"sensapex\"\naddress = \"{address}\"\ndev_id = 1\n"
    );
    let path = dir.join("rig.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Requests of type `message_type` the fake has received.
fn count(fake: &SensapexFake, message_type: u16) -> usize {
    fake.received()
        .iter()
        .filter(|r| r.frame.header.message_type == message_type)
        .count()
}

/// A server over the fake at `fake`'s address, run folders under `dir`.
fn serve_over(fake: &SensapexFake, dir: &Path) -> Server {
    let rig_file = write_rig_file(dir, fake.local_addr());
    let runs = dir.join("runs");
    let (rig, _sim, setup, description) = rig_file_setup(&rig_file, runs.clone()).unwrap();
    assert!(description.contains("Sensapex"), "{description}");
    assert_eq!(setup.profile.workflows, ["calibrate", "track", "dissect"]);
    Server::start(
        rig,
        setup,
        ServeOptions {
            listen: "127.0.0.1:0".parse().unwrap(),
            runs_dir: runs,
            token: None,
        },
    )
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn served_over_the_sensapex_fake_frames_arrive_and_the_stop_reaches_the_device() {
    let dir = tempfile::tempdir().unwrap();
    let fake = SensapexFake::start(SensapexFakeConfig::default(), FakeTime::real()).unwrap();
    let server = serve_over(&fake, dir.path());
    let mut client = Client::connect(server.addr).await;
    let state = client.json_where(|m| m["type"] == "state", 10.0).await;
    assert!(
        state["state"]["source"]
            .as_str()
            .unwrap()
            .contains("served Sensapex rig"),
        "{state}"
    );

    // The rig's camera (640x512) at its rate, against credits.
    let t0 = now_us();
    let mut frames = 0;
    while frames < 20 {
        if let Incoming::Frame(h, jpeg) = client.next(30.0).await.expect("a frame") {
            assert_eq!((h.width, h.height), (640, 512));
            assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
            frames += 1;
            client.send(json!({"cmd": "ready"})).await;
        }
    }
    println!(
        "over the Sensapex fake: {frames} frames in {:.2} s",
        (now_us() - t0) as f64 / 1e6
    );

    // A 20 µm jog at 20 µm/s goes to the device as a GOTO_POS; the stop as a STOP.
    let start_x = fake.true_position_um()[0];
    let gotos_before = fake.goto_targets_um().len();
    client.send(json!({"cmd": "jog", "dx_um": 20.0})).await;
    client
        .json_where(|m| m["type"] == "status" && m["moving"] == true, 30.0)
        .await;
    assert!(
        fake.goto_targets_um().len() > gotos_before,
        "the jog did not reach the device"
    );
    let stops_before = count(&fake, msg::STOP);
    let sent = now_us();
    client
        .send(json!({"cmd": "stop", "source": "test over the fake"}))
        .await;
    client
        .json_where(|m| m["type"] == "status" && m["moving"] == false, 30.0)
        .await;
    let ms = (now_us() - sent) as f64 / 1e3;
    assert!(
        count(&fake, msg::STOP) > stops_before,
        "no SMCP STOP reached the fake"
    );
    assert!(!fake.is_moving(), "the fake's axes still move after the stop");
    let stopped_x = fake.true_position_um()[0];
    println!(
        "stop over the fake: the page's status said still {ms:.1} ms after the command; the axis moved {:.2} µm of the 20 µm jog",
        stopped_x - start_x
    );
    assert!(
        stopped_x - start_x < 19.0,
        "the jog ran to its end: it was not stopped"
    );

    // Latched: a jog is refused and nothing more moves the device.
    let state: serde_json::Value =
        serde_json::from_slice(&http(server.addr, "GET", "/api/state", &[]).1).unwrap();
    assert_eq!(state["stop"]["state"], "latched");
    let gotos = fake.goto_targets_um().len();
    client.send(json!({"cmd": "jog", "dx_um": 1.0})).await;
    let refused = client.json_where(|m| m["type"] == "error", 10.0).await;
    assert!(
        refused["message"].as_str().unwrap().contains("STOPPED (latched"),
        "{refused}"
    );
    for _ in 0..5 {
        client.json_where(|m| m["type"] == "status", 10.0).await;
    }
    assert_eq!(
        fake.goto_targets_um().len(),
        gotos,
        "a move reached the device while latched"
    );
    assert!((fake.true_position_um()[0] - stopped_x).abs() < 0.01);
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_controlling_page_closing_during_a_jog_stops_the_device_and_latches() {
    let dir = tempfile::tempdir().unwrap();
    let fake = SensapexFake::start(SensapexFakeConfig::default(), FakeTime::real()).unwrap();
    let server = serve_over(&fake, dir.path());
    let mut client = Client::connect(server.addr).await;
    let start_x = fake.true_position_um()[0];
    client.send(json!({"cmd": "jog", "dx_um": 20.0})).await;
    client
        .json_where(|m| m["type"] == "status" && m["moving"] == true, 30.0)
        .await;
    let stops_before = count(&fake, msg::STOP);
    let closed = now_us();
    client.close().await;
    let addr = server.addr;
    let state = tokio::task::spawn_blocking(move || {
        for _ in 0..200 {
            let state: serde_json::Value =
                serde_json::from_slice(&http(addr, "GET", "/api/state", &[]).1).unwrap();
            if state["stop"]["state"] == "latched" {
                return state;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        panic!("the stop did not latch after the controlling page went away");
    })
    .await
    .unwrap();
    assert!(
        state["stop"]["reason"].as_str().unwrap().contains("went away"),
        "{state}"
    );
    // The worker sends the Stop after tripping the latch: give it a moment, then look.
    let mut waited_ms = 0;
    while count(&fake, msg::STOP) == stops_before && waited_ms < 10_000 {
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        waited_ms += 20;
    }
    assert!(
        count(&fake, msg::STOP) > stops_before,
        "no SMCP STOP reached the fake"
    );
    while fake.is_moving() && waited_ms < 10_000 {
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        waited_ms += 20;
    }
    assert!(!fake.is_moving(), "the fake's axes still move");
    let moved = fake.true_position_um()[0] - start_x;
    println!(
        "page closed mid-jog: latched and STOP at the device within {:.1} ms of the close; the axis moved {moved:.2} µm of the 20 µm jog",
        (now_us() - closed) as f64 / 1e3
    );
    assert!(moved < 19.0, "the jog ran to its end: it was not stopped");
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controlling_page_gone_silent_during_a_long_jog_stops_the_device_by_the_deadman() {
    let dir = tempfile::tempdir().unwrap();
    let fake = SensapexFake::start(SensapexFakeConfig::default(), FakeTime::real()).unwrap();
    let server = serve_over(&fake, dir.path());
    let mut client = Client::connect(server.addr).await;
    let start_x = fake.true_position_um()[0];
    // 100 µm at 20 µm/s: five seconds of motion, longer than the deadman's 3 s; far enough to
    // ask for a confirmation first.
    client.send(json!({"cmd": "jog", "dx_um": 100.0})).await;
    let ask = client.json_where(|m| m["type"] == "confirm", 30.0).await;
    client
        .send(json!({"cmd": "confirm", "id": ask["id"].as_u64().unwrap()}))
        .await;
    client
        .json_where(|m| m["type"] == "status" && m["moving"] == true, 30.0)
        .await;
    let stops_before = count(&fake, msg::STOP);
    // Silent from here on: no message, no heartbeat; the socket stays open.
    let silent = now_us();
    let mut waited_ms = 0;
    while count(&fake, msg::STOP) == stops_before && waited_ms < 20_000 {
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        waited_ms += 50;
    }
    assert!(
        count(&fake, msg::STOP) > stops_before,
        "no STOP reached the fake though the page went silent mid-jog"
    );
    let state: serde_json::Value =
        serde_json::from_slice(&http(server.addr, "GET", "/api/state", &[]).1).unwrap();
    assert_eq!(state["stop"]["state"], "latched", "{state}");
    assert!(
        state["stop"]["reason"].as_str().unwrap().contains("went away"),
        "{state}"
    );
    let moved = fake.true_position_um()[0] - start_x;
    println!(
        "page silent mid-jog: STOP at the device {:.0} ms after its last message (deadman 3 s); the axis moved {moved:.1} µm of the 100 µm jog",
        (now_us() - silent) as f64 / 1e3
    );
    assert!(
        moved < 99.0,
        "the jog ran to its end: the deadman did not stop it"
    );
    drop(client);
    server.shutdown();
}
