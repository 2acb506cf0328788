//! The page in a real browser: Debian's `chromium` driven over WebDriver (`chromium-driver`,
//! installed by `.ci/run`) against `micromanip serve` on the simulator. Frames arrive (the
//! page's counter), the page's coordinate mapping passes its checks in the browser, clicking a
//! known cell selects it on the server, four clicked points make a planned path, Esc mid-run
//! stops the simulator and latches, a second browser is read-only. One screenshot per test is
//! kept in `target/tmp/serve-screenshots/` for review.
//!
//! Without `/usr/bin/chromedriver` these tests say so and pass, except under CI (`CI` set),
//! where they fail: CI installs the browser.
#![allow(clippy::unwrap_used)]

mod serve_support;

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use fantoccini::actions::{InputSource, MouseActions, PointerAction, MOUSE_BUTTON_LEFT};
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{json, Value};
use serve_support::{http, percentile, start};

const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
const CHROMIUM: &str = "/usr/bin/chromium";
/// The simulated tool's vibration moves the true tip by a few hundredths of a µm between two
/// looks; a tool still moving after the stop would move by micrometres.
const VIBRATION_BOUND_UM: f64 = 0.5;

/// One browser test at a time: each starts a simulator, a server and a browser on 2 cores.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// A headless Chromium under its own chromedriver, with a fresh profile.
struct Browser {
    client: Client,
    driver: Child,
    _profile: tempfile::TempDir,
}

impl Browser {
    async fn close(mut self) {
        let _ = self.client.close().await;
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// Whether the browser is there; under CI its absence is a failure.
fn browser_available() -> bool {
    if Path::new(CHROMEDRIVER).exists() && Path::new(CHROMIUM).exists() {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "CI needs {CHROMIUM} and {CHROMEDRIVER}: .ci/run installs chromium and chromium-driver"
    );
    eprintln!("skipped: no {CHROMEDRIVER} (apt-get install chromium chromium-driver)");
    false
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn open(url: &str) -> Browser {
    let port = free_port();
    let driver = Command::new(CHROMEDRIVER)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let driver_addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    for _ in 0..100 {
        if TcpStream::connect(driver_addr).is_ok() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let profile = tempfile::tempdir().unwrap();
    // As root Chromium needs --no-sandbox; the rest keeps it off the network and quiet
    // (docs/reference/ui-and-interop.md, DESIGN.md).
    let args = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--window-size=1500,950",
        &format!("--user-data-dir={}", profile.path().display()),
    ];
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({"binary": CHROMIUM, "args": args}),
    );
    // The page holds a socket open for ever: do not wait for "load" to settle.
    caps.insert("pageLoadStrategy".into(), json!("eager"));
    let connector = hyper_util::client::legacy::connect::HttpConnector::new();
    let client = ClientBuilder::new(connector)
        .capabilities(caps)
        .connect(&format!("http://{driver_addr}"))
        .await
        .unwrap();
    client.goto(url).await.unwrap();
    Browser {
        client,
        driver,
        _profile: profile,
    }
}

/// Evaluates `expression` in the page.
async fn eval(b: &Browser, expression: &str) -> Value {
    b.client
        .execute(&format!("return ({expression});"), vec![])
        .await
        .unwrap()
}

/// Waits until `expression` is true in the page.
async fn wait_for(b: &Browser, expression: &str, timeout_s: f64) {
    let steps = (timeout_s / 0.1) as usize;
    for _ in 0..steps {
        if eval(b, expression).await == Value::Bool(true) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("not within {timeout_s} s in the page: {expression}");
}

/// Waits until the server's state satisfies `check`.
async fn wait_state(addr: SocketAddr, check: impl Fn(&Value) -> bool, timeout_s: f64, what: &str) -> Value {
    let steps = (timeout_s / 0.1) as usize;
    for _ in 0..steps {
        let state: Value = serde_json::from_slice(&http(addr, "GET", "/api/state", &[]).1).unwrap();
        if check(&state) {
            return state;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the server's state never showed {what} within {timeout_s} s");
}

/// Clicks the page at an image point (through the page's own mapping).
async fn click_image(b: &Browser, x: f64, y: f64) {
    let at = eval(b, &format!("window.__ui.pageFromImage({x}, {y})")).await;
    let (px, py) = (at[0].as_f64().unwrap(), at[1].as_f64().unwrap());
    let mouse = MouseActions::new("mouse".into())
        .then(PointerAction::MoveTo {
            duration: None,
            x: px.round(),
            y: py.round(),
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    b.client.perform_actions(mouse).await.unwrap();
}

fn screenshot_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("serve-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

async fn screenshot(b: &Browser, name: &str) {
    let png = b.client.screenshot().await.unwrap();
    let path = screenshot_dir().join(format!("{name}.png"));
    std::fs::write(&path, png).unwrap();
    println!("screenshot: {}", path.display());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_arrive_in_chromium_and_the_mapping_checks_pass_there() {
    if !browser_available() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().await;
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let b = open(&server.url()).await;
    wait_for(&b, "window.__ui && window.__ui.frames > 0", 30.0).await;
    let first = eval(&b, "window.__ui.frames").await.as_f64().unwrap();
    tokio::time::sleep(Duration::from_secs(5)).await;
    let after = eval(&b, "window.__ui.frames").await.as_f64().unwrap();
    let ages: Vec<f64> = serde_json::from_value(eval(&b, "window.__ui.frameAges.slice(-120)").await).unwrap();
    println!(
        "chromium, 1280x1024: {:.1} frames/s drawn over 5 s; frame age at display p50 {:.1} ms, p95 {:.1} ms",
        (after - first) / 5.0,
        percentile(&ages, 0.5),
        percentile(&ages, 0.95)
    );
    assert!(
        after - first > 10.0,
        "frames stopped arriving: {first} then {after}"
    );
    // The coordinate checks of view.js, in this browser.
    let failures = b
        .client
        .execute_async(
            r#"const done = arguments[arguments.length - 1];
            const assert = { ok: (c, m) => { if (!c) throw new Error(m); },
                             equal: (a, e) => { if (a !== e) throw new Error(`${a} !== ${e}`); } };
            import('/ui/test/view_checks.js').then((m) => {
              const failed = [];
              for (const [name, check] of Object.entries(m.checks)) {
                try { check(assert); } catch (e) { failed.push(`${name}: ${e.message}`); }
              }
              done({ ran: Object.keys(m.checks).length, failed });
            }).catch((e) => done({ ran: 0, failed: [String(e)] }));"#,
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(failures["failed"], json!([]), "{failures}");
    assert!(failures["ran"].as_u64().unwrap() >= 4);
    screenshot(&b, "frames").await;
    b.close().await;
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clicking_a_known_cell_selects_it_on_the_server() {
    if !browser_available() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().await;
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let b = open(&server.url()).await;
    wait_for(
        &b,
        "window.__ui && window.__ui.frames > 0 && window.__ui.role === 'controller'",
        30.0,
    )
    .await;
    b.client
        .find(Locator::Id("segment"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let state = wait_state(
        server.addr,
        |s| !s["cells"].as_array().unwrap().is_empty(),
        120.0,
        "cells",
    )
    .await;
    wait_for(&b, "window.__ui.labelsReady", 30.0).await;
    // The largest cell, clicked at its point.
    let cell = state["cells"]
        .as_array()
        .unwrap()
        .iter()
        .max_by_key(|c| c["area_px"].as_u64().unwrap())
        .unwrap()
        .clone();
    let label = cell["label"].as_u64().unwrap();
    let (x, y) = (
        cell["centroid_px"][0].as_f64().unwrap(),
        cell["centroid_px"][1].as_f64().unwrap(),
    );
    click_image(&b, x, y).await;
    let state = wait_state(
        server.addr,
        |s| {
            s["selected"]
                .as_array()
                .unwrap()
                .iter()
                .any(|l| l.as_u64() == Some(label))
        },
        30.0,
        "the clicked cell selected",
    )
    .await;
    let planned_or_refused =
        state["preview_paths"].as_array().unwrap().len() + state["preview_refused"].as_array().unwrap().len();
    println!(
        "clicked cell {label} at ({x:.0}, {y:.0}) px: selected {:?}; preview: {} paths, refused {:?}",
        state["selected"],
        state["preview_paths"].as_array().unwrap().len(),
        state["preview_refused"]
    );
    assert_eq!(
        planned_or_refused, 1,
        "a selected cell has a planned path or a reason it was refused"
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    screenshot(&b, "cell_selected").await;
    b.close().await;
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn four_clicked_points_make_a_planned_path() {
    if !browser_available() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().await;
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("dfts", runs.path(), None);
    let b = open(&server.url()).await;
    wait_for(
        &b,
        "window.__ui && window.__ui.frames > 0 && window.__ui.role === 'controller'",
        30.0,
    )
    .await;
    b.client
        .find(Locator::Css("input[name=mode][value=points]"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let square = [(400.0, 300.0), (800.0, 300.0), (800.0, 700.0), (400.0, 700.0)];
    for (x, y) in square {
        click_image(&b, x, y).await;
    }
    let state = wait_state(
        server.addr,
        |s| s["drawn_path"].as_array().is_some_and(|p| p.len() == 4),
        30.0,
        "a four-point path",
    )
    .await;
    let path = state["drawn_path"].as_array().unwrap();
    for (p, (x, y)) in path.iter().zip(square) {
        // The page maps the click back to the image within a pixel (rounding to CSS px).
        let zoom = 1.0_f64.max(1280.0 / 1000.0);
        assert!(
            (p[0].as_f64().unwrap() - x).abs() <= zoom && (p[1].as_f64().unwrap() - y).abs() <= zoom,
            "{p} vs ({x}, {y})"
        );
    }
    assert!(state["drawn_path_error"].is_null());
    tokio::time::sleep(Duration::from_millis(300)).await;
    screenshot(&b, "path_planned").await;
    b.close().await;
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn esc_mid_run_stops_the_simulator_and_latches() {
    if !browser_available() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().await;
    let runs = tempfile::tempdir().unwrap();
    let (server, sim) = start("tissue", runs.path(), None);
    let b = open(&server.url()).await;
    wait_for(
        &b,
        "window.__ui && window.__ui.frames > 0 && window.__ui.role === 'controller'",
        30.0,
    )
    .await;
    b.client
        .find(Locator::Css("#wf-calibrate button[type=submit]"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_state(
        server.addr,
        |s| s["phase"] == "calibrate",
        120.0,
        "the calibration trajectory",
    )
    .await;
    // Esc, with the focus on the live view.
    b.client
        .find(Locator::Id("view"))
        .await
        .unwrap()
        .send_keys("\u{E00C}")
        .await
        .unwrap();
    let state = wait_state(
        server.addr,
        |s| s["stop"]["state"] == "latched",
        10.0,
        "the stop latched",
    )
    .await;
    assert!(
        state["stop"]["reason"].as_str().unwrap().contains("Esc"),
        "{state}"
    );
    let state = wait_state(
        server.addr,
        |s| s["mode"]["mode"] == "idle",
        60.0,
        "the run ended",
    )
    .await;
    assert!(
        state["last_ending"].as_str().unwrap().contains("stopped"),
        "{state}"
    );
    // The simulator's tool is at rest and stays so: its status says still, and the true tip
    // only jitters (the simulated vibration, well under a micrometre).
    let truth = sim.ground_truth();
    let before = truth.tip_robot_now();
    tokio::time::sleep(Duration::from_millis(700)).await;
    let after = truth.tip_robot_now();
    let moved =
        ((after.x - before.x).powi(2) + (after.y - before.y).powi(2) + (after.z - before.z).powi(2)).sqrt();
    assert!(
        !server.hub.is_moving(),
        "the manipulator reports motion after the stop"
    );
    assert!(
        moved < VIBRATION_BOUND_UM,
        "the tool moved {moved} µm after the stop"
    );
    wait_for(
        &b,
        "document.getElementById('stop-state').textContent.startsWith('STOPPED (latched')",
        10.0,
    )
    .await;
    screenshot(&b, "esc_latched").await;
    b.close().await;
    server.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_browser_watches_read_only() {
    if !browser_available() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().await;
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let first = open(&server.url()).await;
    wait_for(&first, "window.__ui && window.__ui.role === 'controller'", 30.0).await;
    let second = open(&server.url()).await;
    wait_for(
        &second,
        "window.__ui && window.__ui.frames > 0 && window.__ui.role === 'viewer'",
        30.0,
    )
    .await;
    let role = second
        .client
        .find(Locator::Id("role"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(role, "WATCHING (read-only)");
    assert_eq!(
        eval(&second, "document.querySelector('[data-jog]').disabled").await,
        json!(true)
    );
    // A key press on the watcher's page is refused by the server, in words.
    second
        .client
        .find(Locator::Id("view"))
        .await
        .unwrap()
        .send_keys("\u{E014}")
        .await
        .unwrap();
    wait_for(
        &second,
        "window.__ui.errors.some((e) => e.includes('read-only'))",
        10.0,
    )
    .await;
    let state: Value = serde_json::from_slice(&http(server.addr, "GET", "/api/state", &[]).1).unwrap();
    assert_eq!(state["controller"], eval(&first, "window.__ui.client").await);
    screenshot(&second, "second_read_only").await;
    second.close().await;
    first.close().await;
    server.shutdown();
}

/// A dissection picked and started in the page, photographed while it cuts (for review and the
/// docs; minutes long, so not in the default run).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "minutes: cargo test -p micromanip --profile ci --test serve_browser -- --ignored --nocapture dissection"]
async fn a_dissection_picked_in_the_page_cuts_with_its_paths_coloured_by_state() {
    if !browser_available() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().await;
    let runs = tempfile::tempdir().unwrap();
    let (server, _sim) = start("tissue", runs.path(), None);
    let b = open(&server.url()).await;
    wait_for(
        &b,
        "window.__ui && window.__ui.frames > 0 && window.__ui.role === 'controller'",
        30.0,
    )
    .await;
    b.client
        .find(Locator::Id("segment"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let state = wait_state(
        server.addr,
        |s| !s["cells"].as_array().unwrap().is_empty(),
        120.0,
        "cells",
    )
    .await;
    wait_for(&b, "window.__ui.labelsReady", 30.0).await;
    // The two largest cells.
    let mut cells = state["cells"].as_array().unwrap().clone();
    cells.sort_by_key(|c| std::cmp::Reverse(c["area_px"].as_u64().unwrap()));
    for c in cells.iter().take(2) {
        click_image(
            &b,
            c["centroid_px"][0].as_f64().unwrap(),
            c["centroid_px"][1].as_f64().unwrap(),
        )
        .await;
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let state = wait_state(
        server.addr,
        |s| s["selected"].as_array().unwrap().len() == 2,
        30.0,
        "two cells",
    )
    .await;
    println!(
        "selected {:?}, refused {:?}",
        state["selected"], state["preview_refused"]
    );
    b.client
        .find(Locator::Css("#wf-dissect button[type=submit]"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_state(server.addr, |s| s["phase"] == "cutting", 900.0, "cutting").await;
    tokio::time::sleep(Duration::from_secs(8)).await;
    screenshot(&b, "dissect_cutting").await;
    let state = wait_state(
        server.addr,
        |s| s["mode"]["mode"] == "idle",
        1800.0,
        "the run's end",
    )
    .await;
    println!(
        "cell states {:?}; ending {:?}",
        state["cell_states"], state["last_ending"]
    );
    tokio::time::sleep(Duration::from_secs(3)).await;
    screenshot(&b, "dissect_done").await;
    b.close().await;
    server.shutdown();
}
