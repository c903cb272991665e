//! `battle label` over raw HTTP: every request needs the token (none: 401, a wrong one: 403),
//! nothing from a request reaches the filesystem, bad forms are 4xx and change nothing, answers
//! go to the labels file and undo takes them back, and a Sawyer task's segments are served as
//! animated GIFs drawn from the stored observations.

mod common;

use common::label::{fixture_run, http, label_lines, start_label};

#[test]
fn the_token_and_the_paths_are_checked_and_bad_forms_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let labels = fixture_run(dir.path(), "pendulum", 50);
    let server = start_label(&dir.path().join("run"));
    let (a, t) = (server.addr.as_str(), server.token.as_str());
    assert!(std::fs::read(&labels).unwrap().is_empty(), "created empty");
    // The token: none is 401, a wrong one 403, on every route (and on unknown ones).
    for target in ["/", "/state", "/media/0/0", "/nope", "/../config.toml"] {
        assert_eq!(http(a, "GET", target, b"").status, 401, "{target}");
        let wrong = format!("{target}?t=0123456789abcdef0123456789abcdef");
        assert_eq!(http(a, "GET", &wrong, b"").status, 403, "{target}");
        assert_eq!(http(a, "GET", &format!("{target}?t="), b"").status, 403);
    }
    assert_eq!(
        http(a, "POST", "/label", b"query_id=0&label=left").status,
        401
    );
    assert_eq!(
        http(a, "POST", "/label?t=x", b"query_id=0&label=left").status,
        403
    );
    // The page: embedded, nothing loaded from elsewhere, no caching, no referrer.
    let page = http(a, "GET", &format!("/?t={t}"), b"");
    assert_eq!(page.status, 200);
    let html = page.text();
    assert!(html.contains("<script>") && html.contains("ArrowLeft"));
    for external in [
        "src=\"http",
        "href=\"http",
        "@import",
        "url(http",
        "//fonts.",
    ] {
        assert!(!html.contains(external), "{external}");
    }
    assert_eq!(page.header("cache-control"), Some("no-store"));
    assert_eq!(page.header("referrer-policy"), Some("no-referrer"));
    assert!(
        page.header("content-security-policy")
            .unwrap()
            .contains("default-src 'self'")
    );
    // Only fixed routes: no path from a request names a file.
    for target in [
        "/config.toml",
        "/labels.jsonl",
        "/media/../config.toml",
        "/media/..%2f..%2fconfig.toml/0",
        "/media/0/0/../../../../etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/media",
        "/state/x",
    ] {
        let r = http(a, "GET", &format!("{target}?t={t}"), b"");
        assert!(
            (400..500).contains(&r.status),
            "{target}: {} {}",
            r.status,
            r.text()
        );
        assert!(!r.text().contains("task ="), "{target}");
    }
    for (target, status) in [
        ("/media/0/2", 400),
        ("/media/-1/0", 400),
        ("/media/x/0", 400),
        ("/media/99999999999999999999999/0", 400),
        ("/media/7/0", 404),
    ] {
        assert_eq!(
            http(a, "GET", &format!("{target}?t={t}"), b"").status,
            status,
            "{target}"
        );
    }
    // The state lists the round's 3 open queries.
    let s = http(a, "GET", &format!("/state?t={t}"), b"").json();
    assert_eq!(s["round_total"], 3);
    assert_eq!(s["open"].as_array().unwrap().len(), 3);
    assert_eq!(s["open"][0]["start"], serde_json::json!([0, 0]));
    assert_eq!(s["run"]["frames"], false, "pendulum is plotted");
    let svg = http(a, "GET", &format!("/media/0/1?t={t}"), b"");
    assert_eq!(svg.status, 200);
    assert_eq!(svg.header("content-type"), Some("image/svg+xml"));
    // Bad forms: 4xx, nothing written.
    for body in [
        &b""[..],
        b"query_id=0",
        b"label=left",
        b"query_id=0&label=up",
        b"query_id=zero&label=left",
        b"query_id=0&label=left&run_id=other",
        b"query_id=0&label=left&query_id=1",
        b"\xff\xfe",
        b"query_id=0&label=left\n{\"query_id\": 1, \"label\": 1}",
    ] {
        let r = http(a, "POST", &format!("/label?t={t}"), body);
        assert_eq!(r.status, 400, "{body:?}: {}", r.text());
    }
    let r = http(
        a,
        "POST",
        &format!("/label?t={t}"),
        b"query_id=9&label=left",
    );
    assert_eq!(r.status, 404, "not a pending query");
    assert_eq!(
        http(a, "GET", &format!("/label?t={t}"), b"").status,
        405,
        "GET on a POST route"
    );
    assert!(
        std::fs::read(&labels).unwrap().is_empty(),
        "nothing written"
    );
    // An answer, a repeat (409), an undo, an undo with nothing left (409).
    let run_id = pbrl::run_id(&dir.path().join("run"), 3);
    let r = http(
        a,
        "POST",
        &format!("/label?t={t}"),
        b"query_id=1&label=right",
    );
    assert_eq!(r.status, 200, "{}", r.text());
    assert_eq!(r.json()["round_answered"], 1);
    assert_eq!(r.json()["last"]["query_id"], 1);
    assert_eq!(
        label_lines(&labels),
        [(Some(run_id.clone()), 1, serde_json::json!(1))]
    );
    assert!(
        pbrl::read_labels(&labels).is_ok(),
        "the run's reader takes it"
    );
    let r = http(
        a,
        "POST",
        &format!("/label?t={t}"),
        b"query_id=1&label=left",
    );
    assert_eq!(r.status, 409);
    let r = http(a, "POST", &format!("/undo?t={t}"), b"");
    assert_eq!(r.status, 200, "{}", r.text());
    assert_eq!(r.json()["round_answered"], 0);
    assert!(label_lines(&labels).is_empty());
    assert_eq!(http(a, "POST", &format!("/undo?t={t}"), b"").status, 409);
}

#[test]
fn a_sawyer_tasks_segments_are_served_as_animations() {
    let dir = tempfile::tempdir().unwrap();
    fixture_run(dir.path(), "drawer-open", 50);
    let server = start_label(&dir.path().join("run"));
    let (a, t) = (server.addr.as_str(), server.token.as_str());
    let s = http(a, "GET", &format!("/state?t={t}"), b"").json();
    assert_eq!(s["run"]["task"], "drawer-open");
    assert_eq!(s["run"]["frames"], true);
    for side in 0..2 {
        let started = std::time::Instant::now();
        let r = http(a, "GET", &format!("/media/2/{side}?t={t}"), b"");
        assert_eq!(r.status, 200, "{}", r.text());
        assert_eq!(r.header("content-type"), Some("image/gif"));
        assert!(r.body.starts_with(b"GIF89a"));
        let dir2 = tempfile::tempdir().unwrap();
        let gif = dir2.path().join("s.gif");
        std::fs::write(&gif, &r.body).unwrap();
        let frames = envs::render::read_gif(&gif).unwrap();
        assert_eq!(frames.len(), 50, "one frame per step");
        assert_eq!((frames[0].0.width(), frames[0].0.height()), (320, 240));
        // The arm moves over the segment.
        assert!(frames[0].0.count_differing(&frames[49].0) > 100);
        eprintln!(
            "drawer-open segment {side}: {:.2} s",
            started.elapsed().as_secs_f64()
        );
    }
}
