//! The operator page in a real browser: headless Chromium (Debian's `chromium` and
//! `chromium-driver`, which `.ci/run` installs) driven over chromedriver's W3C WebDriver API,
//! during a simulated mission. Markers appear and then update live; a click on a marker opens
//! its class probabilities and its clean audio; a page loaded later gets the whole map at once.
//! The last screenshot is kept in the test's output (`target/tmp/dashboard*.png`).

use crate::common;

use std::{
    path::{Path, PathBuf},
    process::{Command, Stdio},
    time::{Duration, Instant},
};

use base64::Engine;
use common::Stopped;
use serde_json::{json, Value};
use tapmap_runtime::testing::free_loopback_port;

const CHROMIUM: &str = "/usr/bin/chromium";

fn chromedriver() -> PathBuf {
    let path = PathBuf::from("/usr/bin/chromedriver");
    assert!(
        path.exists() && Path::new(CHROMIUM).exists(),
        "this test needs Debian's chromium and chromium-driver (apt-get install chromium \
         chromium-driver; .ci/run installs them)"
    );
    path
}

/// A WebDriver session of one headless Chromium.
pub(crate) struct Browser {
    base: String,
    session: String,
    _driver: Stopped,
    _profile: tempfile::TempDir,
}

impl Browser {
    pub(crate) fn start() -> Self {
        let port = free_loopback_port();
        let driver = Command::new(chromedriver())
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let driver = Stopped(driver);
        let base = format!("http://127.0.0.1:{port}");
        wait_until("chromedriver to answer", Duration::from_secs(60), || {
            let mut response = ureq::get(&format!("{base}/status")).call().ok()?;
            let status: Value = response.body_mut().read_json().ok()?;
            status["value"]["ready"].as_bool().filter(|ready| *ready)
        });
        let profile = tempfile::tempdir().unwrap();
        let capabilities = json!({
            "capabilities": { "alwaysMatch": {
                "browserName": "chrome",
                "goog:chromeOptions": {
                    "binary": CHROMIUM,
                    "args": [
                        "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                        "--no-first-run", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync", "--disable-quic",
                        "--autoplay-policy=no-user-gesture-required",
                        "--window-size=1280,800",
                        format!("--user-data-dir={}", profile.path().display()),
                    ],
                },
            }},
        });
        let created = post(&format!("{base}/session"), &capabilities);
        let session = created["value"]["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no WebDriver session: {created}"))
            .to_string();
        Self {
            base,
            session,
            _driver: driver,
            _profile: profile,
        }
    }

    fn url(&self, path: &str) -> String {
        format!("{}/session/{}{path}", self.base, self.session)
    }

    pub(crate) fn open(&self, page: &str) {
        post(&self.url("/url"), &json!({ "url": page }));
    }

    pub(crate) fn eval(&self, script: &str) -> Value {
        post(
            &self.url("/execute/sync"),
            &json!({ "script": script, "args": [] }),
        )["value"]
            .clone()
    }

    /// A real mouse click at a viewport position.
    fn click(&self, x: f64, y: f64) {
        post(
            &self.url("/actions"),
            &json!({ "actions": [{
                "type": "pointer", "id": "mouse", "parameters": { "pointerType": "mouse" },
                "actions": [
                    { "type": "pointerMove", "duration": 0, "origin": "viewport",
                      "x": x.round() as i64, "y": y.round() as i64 },
                    { "type": "pointerDown", "button": 0 },
                    { "type": "pointerUp", "button": 0 },
                ],
            }]}),
        );
    }

    pub(crate) fn screenshot(&self, name: &str) -> PathBuf {
        let mut response = ureq::get(&self.url("/screenshot"))
            .call()
            .expect("screenshot");
        let body: Value = response.body_mut().read_json().unwrap();
        let png = base64::engine::general_purpose::STANDARD
            .decode(body["value"].as_str().unwrap())
            .unwrap();
        let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
        std::fs::write(&path, png).unwrap();
        eprintln!("screenshot: {}", path.display());
        path
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = ureq::delete(&format!("{}/session/{}", self.base, self.session)).call();
    }
}

fn post(url: &str, body: &Value) -> Value {
    let mut response = ureq::post(url)
        .send_json(body)
        .unwrap_or_else(|err| panic!("POST {url}: {err}"));
    response.body_mut().read_json().unwrap()
}

pub(crate) fn wait_until<T>(
    what: &str,
    timeout: Duration,
    mut probe: impl FnMut() -> Option<T>,
) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(value) = probe() {
            return value;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn the_operator_page_shows_markers_live_and_plays_a_tap() {
    let chromedriver_ok = chromedriver();
    drop(chromedriver_ok);
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = tempfile::tempdir().unwrap();
    let page_port = free_loopback_port();
    let log = std::fs::File::create(out.path().join("mission.log")).unwrap();
    // The small world at 3× real time: long enough to watch markers arrive.
    let mission = Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .args(["mission", "--gamma", "0.5", "--real-time-factor", "3"])
        .arg("--world")
        .arg(repo.join("worlds/small.yaml"))
        .arg("--out")
        .arg(out.path().join("run"))
        .arg("--dashboard")
        .arg(format!("127.0.0.1:{page_port}"))
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .expect("tapmap mission starts");
    let _mission = Stopped(mission);
    let page = format!("http://127.0.0.1:{page_port}/");
    wait_until("the page to be served", Duration::from_secs(120), || {
        ureq::get(&format!("{page}healthz")).call().ok()
    });

    let browser = Browser::start();
    browser.open(&page);
    let markers = "return window.tapmap ? window.tapmap.markerCount() : -1";
    let first = wait_until("a first marker", Duration::from_secs(180), || {
        browser.eval(markers).as_i64().filter(|n| *n >= 1)
    });
    // Markers keep coming on the same page, without a reload.
    wait_until("the markers to update", Duration::from_secs(180), || {
        browser.eval(markers).as_i64().filter(|n| *n > first)
    });
    let legend = browser.eval("return document.querySelectorAll('#legend li').length");
    assert_eq!(legend, json!(8), "the legend lists the eight classes");
    wait_until(
        "the services and taps to show",
        Duration::from_secs(60),
        || {
            let alive = browser.eval(
                "return [...document.querySelectorAll('#alive li')].map(li => li.dataset.service)",
            );
            let services: Vec<&str> = alive.as_array()?.iter().filter_map(Value::as_str).collect();
            let done = browser.eval("return document.getElementById('taps-done').textContent");
            let done: i64 = done.as_str()?.parse().ok()?;
            (services.contains(&"executor") && services.contains(&"mapper") && done >= 1)
                .then_some(())
        },
    );

    // A click on a marker opens its probabilities and its clean audio.
    let target = browser.eval(
        "const id = [...window.tapmap.page.markers.keys()][0]; \
         return { id, at: window.tapmap.screenOf(id) };",
    );
    let (x, y) = (
        target["at"]["x"].as_f64().unwrap(),
        target["at"]["y"].as_f64().unwrap(),
    );
    browser.click(x, y);
    let shown = wait_until("the tap panel", Duration::from_secs(30), || {
        let panel = browser.eval(
            "const p = document.getElementById('tap-panel'); \
             return p.hidden ? null : { id: p.dataset.tapId, \
               rows: document.querySelectorAll('#tap-probabilities tr').length };",
        );
        panel.is_object().then_some(panel)
    });
    assert_eq!(shown["rows"], json!(8), "one probability per class");
    let tap_id = shown["id"].as_str().unwrap().to_string();
    wait_until(
        "the clip to load in the page",
        Duration::from_secs(30),
        || {
            let state = browser.eval(
                "const a = document.getElementById('tap-audio'); \
             return { ready: a.readyState, error: a.error ? a.error.code : null, \
                      duration: a.duration };",
            );
            assert!(
                state["error"].is_null(),
                "the audio element failed: {state}"
            );
            (state["ready"].as_i64()? >= 1).then_some(())
        },
    );
    let mut wav = ureq::get(&format!("{page}api/taps/{tap_id}/clean.wav"))
        .call()
        .expect("the clip is served");
    let bytes = wav.body_mut().read_to_vec().unwrap();
    assert_eq!(&bytes[..4], b"RIFF");
    let shot = browser.screenshot("dashboard.png");
    assert!(std::fs::metadata(shot).unwrap().len() > 10_000);

    // A page that joins late gets the whole map at once.
    let now = browser.eval(markers).as_i64().unwrap();
    let late = Browser::start();
    late.open(&page);
    wait_until(
        "the late page to hold the map",
        Duration::from_secs(30),
        || late.eval(markers).as_i64().filter(|n| *n >= now),
    );
    late.screenshot("dashboard-late-joiner.png");
}
