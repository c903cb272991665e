//! `battle label` in a real browser: a tiny `battle pbrl --teacher file:… --set
//! teacher_wait=true` on pendulum waits at its feedback round; headless Chromium, driven through
//! chromedriver (W3C WebDriver over plain HTTP), answers the round with the keys ← (then u to
//! undo it, and ← again), →, = and s; the labels file then holds exactly those answers and the
//! run goes past the round to its end. Screenshots of the page (pendulum, and a drawer-open
//! fixture whose segments are drawn) go to `$CARGO_TARGET_TMPDIR` (`docs/label-page.png` is
//! one of them).
//!
//! Without `chromium` and `chromedriver` on the PATH the test says so and passes, unless
//! `BATTLE_REQUIRE_BROWSER=1` (CI sets it, after installing Debian's `chromium` and
//! `chromium-driver`).

mod common;

use common::label::{
    Killed, fixture_run, http, label_lines, pending_ids, start_label, wait_for, waiting_pbrl,
};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// The first of `names` found on the PATH.
fn find_on_path(names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    names.iter().find_map(|n| {
        std::env::split_paths(&path)
            .map(|d| d.join(n))
            .find(|p| p.is_file())
    })
}

struct Driver {
    child: Child,
    addr: String,
    session: Option<String>,
}

impl Drop for Driver {
    fn drop(&mut self) {
        if let Some(s) = self.session.take() {
            let _ = http(&self.addr, "DELETE", &format!("/session/{s}"), b"");
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Driver {
    fn start(chromedriver: &Path, chromium: &Path) -> Driver {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let addr = format!("127.0.0.1:{port}");
        let mut d = Driver {
            child,
            addr,
            session: None,
        };
        wait_for(30, "chromedriver", || {
            std::net::TcpStream::connect(&d.addr).ok()?;
            let r = http(&d.addr, "GET", "/status", b"");
            (r.status == 200 && r.json()["value"]["ready"] == true).then_some(())
        });
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chromium,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                         "--window-size=1280,860", "--force-device-scale-factor=1"]
            }
        }}});
        let r = http(&d.addr, "POST", "/session", caps.to_string().as_bytes());
        assert_eq!(r.status, 200, "new session: {}", r.text());
        d.session = Some(r.json()["value"]["sessionId"].as_str().unwrap().to_owned());
        d
    }

    fn call(&self, method: &str, path: &str, body: Value) -> Value {
        let s = self.session.as_ref().unwrap();
        let body = if body.is_null() {
            Vec::new()
        } else {
            body.to_string().into_bytes()
        };
        let r = http(&self.addr, method, &format!("/session/{s}{path}"), &body);
        assert_eq!(r.status, 200, "{method} {path}: {}", r.text());
        r.json()["value"].clone()
    }

    fn goto(&self, url: &str) {
        self.call("POST", "/url", json!({ "url": url }));
    }

    fn script(&self, script: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            json!({"script": script, "args": []}),
        )
    }

    /// Presses and releases one key (a WebDriver key value: "\u{E012}" is ←).
    fn key(&self, key: &str) {
        self.call(
            "POST",
            "/actions",
            json!({"actions": [{"type": "key", "id": "keyboard", "actions": [
                {"type": "keyDown", "value": key}, {"type": "keyUp", "value": key}]}]}),
        );
    }

    fn screenshot(&self, path: &Path) {
        let b64 = self.call("GET", "/screenshot", Value::Null);
        let png = base64_decode(b64.as_str().unwrap());
        assert!(png.starts_with(b"\x89PNG"));
        std::fs::write(path, png).unwrap();
        eprintln!("screenshot: {}", path.display());
    }

    /// The query shown once both pictures have loaded.
    fn shown_query(&self, secs: u64) -> String {
        wait_for(secs, "the page to show a query with both pictures", || {
            let v = self.script(
                "const ok = (i) => i.complete && i.naturalWidth > 0; \
                 const q = document.body.dataset.query || ''; \
                 return q && ok(document.getElementById('img0')) && ok(document.getElementById('img1')) ? q : '';",
            );
            let q = v.as_str().unwrap_or_default().to_owned();
            (!q.is_empty()).then_some(q)
        })
    }

    fn query_now(&self) -> String {
        self.script("return document.body.dataset.query || '';")
            .as_str()
            .unwrap_or_default()
            .to_owned()
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for v in s.bytes().filter_map(val) {
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

fn screenshot_dir() -> PathBuf {
    let dir = std::env::var_os("BATTLE_LABEL_SCREENSHOTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_TARGET_TMPDIR")));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_person_answers_a_round_with_the_keys_and_the_run_goes_on() {
    let (Some(chromedriver), Some(chromium)) = (
        find_on_path(&["chromedriver"]),
        find_on_path(&["chromium", "chromium-browser", "google-chrome"]),
    ) else {
        if std::env::var("BATTLE_REQUIRE_BROWSER").as_deref() == Ok("1") {
            panic!("BATTLE_REQUIRE_BROWSER=1 but chromium or chromedriver is not on the PATH");
        }
        // Past the test harness's capture, so that a passing run still shows it.
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr(),
            "label_browser: SKIPPED: chromium and chromedriver are not on the PATH (apt-get install \
             chromium chromium-driver); set BATTLE_REQUIRE_BROWSER=1 to make this a failure"
        );
        return;
    };
    let started = std::time::Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let labels = dir.path().join("labels.jsonl");
    std::fs::write(&labels, "").unwrap();
    let run = dir.path().join("run");
    let log = dir.path().join("pbrl.log");
    let mut pbrl = Killed(
        waiting_pbrl(&run, &labels, true)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap(),
    );
    let pending = pbrl::pending_path(&labels);
    wait_for(120, "the run's config", || {
        run.join("config.toml").exists().then_some(())
    });
    let server = start_label(&run);
    let driver = Driver::start(&chromedriver, &chromium);
    driver.goto(&server.url);
    // The run reaches its round and waits; the page shows the first query.
    wait_for(300, "the round's 4 pending queries", || {
        (pending_ids(&pending).len() == 4).then_some(())
    });
    let mut answered: Vec<(u64, Value)> = Vec::new();
    let mut first = true;
    for (key, label) in [
        ("\u{E012}", json!(0)),
        ("\u{E014}", json!(1)),
        ("=", json!("equal")),
        ("s", json!("skip")),
    ] {
        let q = driver.shown_query(120);
        if first {
            driver.screenshot(&screenshot_dir().join("label-page-pendulum.png"));
            // ←, then u takes it back: the same query is shown again, the file is empty.
            driver.key(key);
            wait_for(30, "the answer", || {
                (label_lines(&labels).len() == 1).then_some(())
            });
            wait_for(30, "the page to offer the undo", || {
                let v = driver.script("return !document.getElementById('b-undo').disabled;");
                (v == json!(true)).then_some(())
            });
            driver.key("u");
            wait_for(30, "the undo", || {
                label_lines(&labels).is_empty().then_some(())
            });
            // The server forgets the answer before the page has fetched the query back: wait for
            // the page (it must show the same query again within the time limit).
            wait_for(30, "undo to show the query again", || {
                (driver.shown_query(30) == q).then_some(())
            });
            first = false;
        }
        driver.key(key);
        wait_for(30, "the next query", || {
            (driver.query_now() != q).then_some(())
        });
        answered.push((q.parse().unwrap(), label));
    }
    let run_id = pbrl::run_id(&run, 0);
    let expected: Vec<(Option<String>, u64, Value)> = answered
        .iter()
        .map(|(q, l)| (Some(run_id.clone()), *q, l.clone()))
        .collect();
    assert_eq!(label_lines(&labels), expected, "exactly the answers given");
    let mut ids: Vec<u64> = answered.iter().map(|a| a.0).collect();
    ids.sort();
    assert_eq!(ids, pending_ids(&pending), "every pending query, once");
    // The run takes the round and goes on to its end.
    let status = wait_for(300, "the run to finish", || pbrl.0.try_wait().unwrap());
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(status.success(), "pbrl: {text}");
    assert!(text.contains("waiting for labels 0/4 (round 0)"), "{text}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 600, "past the round at step 400");
    assert_eq!(
        summary["labels_used"], 3,
        "left, right and equal are stored; skip is not"
    );
    wait_for(30, "the page to see the round answered", || {
        let t = driver.script("return document.getElementById('idle').textContent;");
        t.as_str()
            .is_some_and(|t| t.contains("finished") || t.contains("answered"))
            .then_some(())
    });
    // A Sawyer task: the segments are drawn; the screenshot for the README.
    let sawyer = tempfile::tempdir().unwrap();
    fixture_run(sawyer.path(), "drawer-open", 50);
    let server2 = start_label(&sawyer.path().join("run"));
    driver.goto(&server2.url);
    driver.shown_query(120);
    // Let the animations run a little.
    std::thread::sleep(std::time::Duration::from_millis(1200));
    driver.screenshot(&screenshot_dir().join("label-page.png"));
    let state = http(
        &server2.addr,
        "GET",
        &format!("/state?t={}", server2.token),
        b"",
    )
    .json();
    assert_eq!(state["run"]["frames"], true);
    eprintln!("label_browser: {:.1} s", started.elapsed().as_secs_f64());
}
