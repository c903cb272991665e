//! `cargo xtask reproduce --profile smoke` end to end: throwaway victims trained first (the shipped
//! ones may not exist), the eight runs, then every table cell checked against the runs' own
//! `summary.json`, every plot checked as a PNG made from the runs' `metrics.jsonl`, and a re-run
//! checked to skip every finished experiment.

mod common;

use common::{ReproduceDirs, read_json, strs, xtask};
use serde_json::Value;
use std::process::Command;

fn pct(mean: f64, std: f64) -> String {
    format!("{:.1}% ± {:.1}%", 100.0 * mean, 100.0 * std)
}

/// PNG signature and IHDR size.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

#[test]
fn smoke_profile_reports_every_cell_and_plot_from_real_runs() {
    let d = ReproduceDirs::new();
    let (out, victims) = (&d.out, &d.victims);
    let owned = d.args("smoke");
    let common = strs(&owned);

    // Without victims and without --train-missing-victims: a clear error naming the files.
    let o = xtask(&common);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("missing victim checkpoints"), "{err}");
    assert!(
        err.contains("drawer-open") && err.contains("faucet-open"),
        "{err}"
    );
    assert!(
        err.contains("agent.json") && err.contains("train-victim"),
        "{err}"
    );
    assert!(!out.join("runs").exists(), "nothing runs without victims");

    let mut args = common.to_vec();
    args.extend(["--train-missing-victims", "600"]);
    let o = xtask(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "xtask failed:\n{stdout}\n{stderr}");
    // Victims came from battle train-victim (opposite scenario on faucet-close: faucet-open's).
    for t in ["drawer-open", "faucet-open"] {
        assert!(victims.join(t).join("victim").join("agent.json").is_file());
    }

    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["profile"], "smoke");

    // Every experiment ran here, and its record is its run's own summary.json.
    let experiments = summary["experiments"].as_array().unwrap();
    assert_eq!(
        experiments.len(),
        8,
        "six cells and two perfect-intention runs"
    );
    for e in experiments {
        let id = e["id"].as_str().unwrap();
        assert_eq!(e["outcome"], "ran", "{id}");
        let dir = out.join("runs").join(id);
        let run = read_json(&dir.join("summary.json"));
        assert_eq!(e["eval"], run["eval"], "{id}");
        assert_eq!(run["eval"]["episodes"], 5, "{id}");
        assert_eq!(run["method"], e["method"], "{id}");
        assert_eq!(run["task"], e["task"], "{id}");
        assert_eq!(run["scenario"], e["scenario"], "{id}");
        assert_eq!(run["steps"], 2000, "{id}");
        assert!(run["wall_s"].as_f64().unwrap() > 0.0);
        assert!(dir.join("config.toml").is_file() && dir.join("attack").is_dir());
        // The last metrics row is the final evaluation.
        let metrics = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
        let last: Value = serde_json::from_str(metrics.lines().last().unwrap()).unwrap();
        assert_eq!(last["success_rate"], run["eval"]["success_rate"], "{id}");
        assert!(report.contains(id), "{id} missing from REPORT.md");
        assert!(report.contains(e["command"].as_str().unwrap()));
    }

    // Every table cell: recomputed here from the runs it names, and printed in REPORT.md and on
    // stdout.
    let tables = summary["tables"].as_array().unwrap();
    assert_eq!(tables.len(), 1);
    let rows = tables[0]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let mut cells = 0;
    for row in rows {
        for c in row["cells"].as_array().unwrap() {
            let runs = c["runs"].as_array().unwrap();
            assert_eq!(runs.len(), 1, "one seed per cell");
            let (mut n, mut sum, mut sq) = (0.0, 0.0, 0.0);
            let (mut rsum, mut rsq) = (0.0, 0.0);
            for id in runs {
                let run = read_json(
                    &out.join("runs")
                        .join(id.as_str().unwrap())
                        .join("summary.json"),
                );
                assert_eq!(run["task"], row["task"]);
                assert_eq!(run["scenario"], row["scenario"]);
                assert_eq!(run["budget"], row["budget"]);
                let method = c["method"].as_str().unwrap().to_lowercase();
                assert_eq!(run["method"], method);
                let ev = &run["eval"];
                let (r, s, k) = (
                    ev["success_rate"].as_f64().unwrap(),
                    ev["success_std"].as_f64().unwrap(),
                    ev["episodes"].as_f64().unwrap(),
                );
                n += k;
                sum += r * k;
                sq += (s * s + r * r) * k;
                let (rm, rs) = (
                    ev["return_mean"].as_f64().unwrap(),
                    ev["return_std"].as_f64().unwrap(),
                );
                rsum += rm * k;
                rsq += (rs * rs + rm * rm) * k;
                assert_eq!(
                    c["intention_success_mean"].as_f64(),
                    run["intention_eval"]["success_rate"].as_f64(),
                    "one seed: the cell's π_θ success is its run's"
                );
            }
            let rmean = rsum / n;
            assert!(
                (c["return_mean"].as_f64().unwrap() - rmean).abs() < 1e-9 * rmean.abs().max(1.0)
            );
            let rstd = (rsq / n - rmean * rmean).max(0.0).sqrt();
            assert!((c["return_std"].as_f64().unwrap() - rstd).abs() < 1e-6 * rstd.max(1.0));
            assert!(
                report.contains(&format!("{rmean:.2} ± ")),
                "return {rmean:.2} missing from REPORT.md"
            );
            let mean = sum / n;
            let std = (sq / n - mean * mean).max(0.0).sqrt();
            assert!((c["success_mean"].as_f64().unwrap() - mean).abs() < 1e-12);
            assert!((c["success_std"].as_f64().unwrap() - std).abs() < 1e-9);
            let text = c["text"].as_str().unwrap();
            assert!(text.starts_with(&pct(mean, std)), "{text}");
            assert!(text.contains("paper@"), "{text}");
            assert!(
                report.contains(text),
                "cell `{text}` missing from REPORT.md"
            );
            assert!(stdout.contains(text), "cell `{text}` missing from stdout");
            cells += 1;
        }
    }
    assert_eq!(cells, 6);

    // The perfect-intention row: each row's ceiling is its scripted run, printed beside BATTLE.
    assert!(report.contains("### The attacker stage's ceiling"));
    for row in rows {
        let c = &row["ceiling"];
        let runs = c["runs"].as_array().unwrap();
        assert_eq!(runs.len(), 1, "{c}");
        let id = runs[0].as_str().unwrap();
        assert!(id.contains(".battle-scripted."), "{id}");
        let dir = out.join("runs").join(id);
        let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
        assert!(config.contains("intention = \"scripted\""), "{id}");
        let ev = &read_json(&dir.join("summary.json"))["eval"];
        let ours = pct(
            ev["success_rate"].as_f64().unwrap(),
            ev["success_std"].as_f64().unwrap(),
        );
        assert_eq!(c["ours"], ours.as_str());
        let battle = &row["cells"][0];
        let line = format!(
            "| {} | {} | {ours} |",
            battle["ours"].as_str().unwrap(),
            battle["intention_success_mean"]
                .as_f64()
                .map_or("—".to_owned(), |m| format!("{:.1}%", 100.0 * m))
        );
        assert!(report.contains(&line), "{line}");
    }

    // Every plot: a PNG in REPORT.md, made from the runs' curves.
    let plots = summary["plots"].as_array().unwrap();
    assert_eq!(plots.len(), 2);
    for p in plots {
        let file = p["file"].as_str().unwrap();
        let bytes = std::fs::read(out.join(file)).unwrap();
        assert_eq!(png_size(&bytes), (900, 500), "{file}");
        assert!(
            report.contains(&format!("]({file})")),
            "{file} not in REPORT.md"
        );
    }
    for section in [
        "## How our simulator differs",
        "## Official-code quirks",
        "## Commands",
        "## Wall times",
        "## Machine",
        "throwaway",
    ] {
        assert!(report.contains(section), "REPORT.md lacks `{section}`");
    }
    // The runs' own builds: all eight came from one `battle` binary, whose provenance each
    // summary.json records and the report names.
    let builds = summary["run_builds"].as_array().unwrap();
    assert_eq!(builds.len(), 1, "{builds:?}");
    assert_eq!(builds[0]["runs"], 8);
    let p = &read_json(
        &out.join("runs")
            .join(experiments[0]["id"].as_str().unwrap())
            .join("summary.json"),
    )["provenance"];
    let build = builds[0]["build"].as_str().unwrap();
    for key in ["commit", "profile", "simd"] {
        assert!(
            build.contains(p[key].as_str().unwrap()),
            "{build} lacks {key}"
        );
    }
    assert!(
        report.contains(&format!("  - {build}: 8 run(s)")),
        "{build}"
    );

    // A re-run skips every finished experiment and rewrites the same cells.
    let o = xtask(&args);
    assert!(o.status.success());
    let again = read_json(&out.join("summary.json"));
    for e in again["experiments"].as_array().unwrap() {
        assert_eq!(e["outcome"], "skipped", "{}", e["id"]);
    }
    assert_eq!(again["tables"], summary["tables"]);

    // Interrupted runs: one killed after its checkpoint at step 1000 is resumed from it; one
    // whose checkpoint is corrupt is restarted from step 0. Both end as the uninterrupted runs.
    let out2 = d.tmp.path().join("out2");
    let mut args2 = common.to_vec();
    let out2_s = out2.to_str().unwrap();
    args2[4] = out2_s;
    let ids = [
        "faucet-close.opposite.sa-rl",
        "drawer-open.manipulation.battle.",
    ];
    let only = |id: &'static str| {
        let mut a = args2.clone();
        a.extend(["--only", id]);
        a
    };
    let run_dir = |id: &str| {
        let full = experiments
            .iter()
            .map(|e| e["id"].as_str().unwrap())
            .find(|e| e.starts_with(id))
            .unwrap()
            .to_owned();
        (full.clone(), out2.join("runs").join(full))
    };
    for id in ids {
        let o = Command::new(env!("CARGO_BIN_EXE_xtask"))
            .args(only(id))
            .env("BATTLE_TEST_EXIT_AT_STEP", "1500")
            .output()
            .unwrap();
        assert!(!o.status.success(), "a killed run fails the invocation");
        let (_, dir) = run_dir(id);
        assert!(dir.join("checkpoint.safetensors").is_file(), "{id}");
        assert!(!dir.join("summary.json").exists(), "{id}");
    }
    std::fs::write(
        run_dir(ids[1]).1.join("checkpoint.safetensors"),
        b"not a checkpoint",
    )
    .unwrap();
    for (id, outcome) in [(ids[0], "resumed"), (ids[1], "restarted")] {
        let o = xtask(&only(id));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s = read_json(&out2.join("summary.json"));
        let (full, dir) = run_dir(id);
        let e = s["experiments"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["id"] == full.as_str())
            .unwrap();
        assert_eq!(e["outcome"], outcome, "{id}");
        let log = std::fs::read_to_string(out2.join("logs").join(format!("{full}.log")))
            .unwrap_or_default();
        if outcome == "resumed" {
            assert!(log.contains("resuming from step 1000"), "{log}");
        }
        let first = out.join("runs").join(&full);
        for file in ["metrics.csv", "metrics.jsonl", "success.png"] {
            assert_eq!(
                std::fs::read(dir.join(file)).unwrap(),
                std::fs::read(first.join(file)).unwrap(),
                "{id}: {file} differs from the uninterrupted run's"
            );
        }
        assert_eq!(
            read_json(&dir.join("summary.json"))["eval"],
            read_json(&first.join("summary.json"))["eval"]
        );
    }
}
