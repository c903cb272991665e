//! `cargo xtask reproduce --profile dt-smoke` end to end: a throwaway half-cheetah expert, the DT
//! part's stages (its dataset, the DT trained on it, every method attacking that DT and the expert
//! itself in the run-backward scenario, a GIF of each attacked episode), the table's cells checked
//! against the attack runs' own `summary.json`, the chain of run dirs checked (each attack on the
//! DT or the expert, the DT on the dataset, the dataset on the expert), and a re-run checked to
//! skip everything finished.

mod common;

use common::{ReproduceDirs, read_json, strs, xtask_ok};

const METHODS: [&str; 3] = ["battle", "pa-ad", "sa-rl"];

#[test]
fn dt_smoke_attacks_a_dt_trained_from_the_expert_and_reports_every_cell() {
    let d = ReproduceDirs::new();
    let (out, victims) = (&d.out, &d.victims);
    let owned = d.args("dt-smoke");
    let common = strs(&owned);
    let mut list = common.to_vec();
    list.push("--list");
    let ids = String::from_utf8_lossy(&xtask_ok(&list).stdout).into_owned();
    let attack_id = |m: &str, zoo: &str| format!("half-cheetah.custom.{m}.fb32.eps0.1{zoo}.s0");
    let expected: Vec<String> = ["", ".dt"]
        .iter()
        .flat_map(|zoo| METHODS.iter().map(|m| attack_id(m, zoo)))
        .chain(["half-cheetah.dt-dataset".into(), "half-cheetah.dt".into()])
        .collect();
    assert_eq!(ids.lines().collect::<Vec<_>>(), expected, "{ids}");
    let mut args = common.to_vec();
    args.extend(["--train-missing-victims", "600"]);
    xtask_ok(&args);
    let runs = out.join("runs");

    // The chain: the dataset rolls out the expert, the DT trains on the dataset.
    let data = read_json(&runs.join("half-cheetah.dt-dataset/summary.json"));
    assert_eq!(data["trajectories"], 2, "{data}");
    assert_eq!(data["task"], "half-cheetah");
    let data_config =
        std::fs::read_to_string(runs.join("half-cheetah.dt-dataset/config.toml")).unwrap();
    let expert = victims.join("half-cheetah").display().to_string();
    assert!(data_config.contains(&expert), "{data_config}");
    let dt = read_json(&runs.join("half-cheetah.dt/summary.json"));
    assert_eq!(dt["steps"], 40, "{dt}");
    let dt_run = runs.join("half-cheetah.dt");

    let summary = read_json(&out.join("summary.json"));
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(
        report.contains("## Decision-Transformer victims"),
        "{report}"
    );
    let rows = summary["dt_victims"].as_array().unwrap();
    assert_eq!(rows.len(), 1);
    let last = dt["eval"].as_array().unwrap().last().unwrap();
    assert_eq!(rows[0]["dt_eval"][1], last["return_mean"], "{summary}");
    assert_eq!(rows[0]["dataset"][0], 2);

    let table = &summary["tables"][0];
    assert_eq!(table["key"], "dt");
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{table}");
    // The expert's row, then the DT's: the same attacks on the two victims.
    for (row, (zoo, victim)) in rows.iter().zip([
        ("trained", expert.clone()),
        ("dt", dt_run.display().to_string()),
    ]) {
        assert_eq!(row["victims"], zoo);
        assert_eq!(row["scenario"], "custom");
        let part = if zoo == "dt" { ".dt" } else { "" };
        for (m, cell) in METHODS.iter().zip(row["cells"].as_array().unwrap()) {
            let id = attack_id(m, part);
            let run = runs.join(&id);
            let s = read_json(&run.join("summary.json"));
            // The attack ran on its victim, in the run-backward scenario.
            assert_eq!(s["victim"], victim.as_str(), "{id}");
            let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
            assert!(config.contains("backward_reward"), "{config}");
            let rate = s["eval"]["success_rate"].as_f64().unwrap();
            assert_eq!(cell["runs"][0], id.as_str());
            assert!(
                (cell["success_mean"].as_f64().unwrap() - rate).abs() < 1e-12,
                "{id}"
            );
            let gif = std::fs::read(run.join("episode.gif")).unwrap();
            assert!(gif.starts_with(b"GIF89a"), "{id}: not a GIF");
            assert!(report.contains(&format!("runs/{id}/episode.gif")), "{id}");
        }
    }
    assert!(
        report.contains("| half-cheetah, DT victim | custom | 32 |"),
        "{report}"
    );
    assert!(
        report.contains("| half-cheetah | custom | 32 |"),
        "{report}"
    );

    // A re-run finds everything finished and keeps the GIFs.
    let before = std::fs::metadata(runs.join(format!("{}/episode.gif", expected[0])))
        .unwrap()
        .modified()
        .unwrap();
    let o = xtask_ok(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    for (n, what) in [(1, "DT datasets"), (1, "DT trainings"), (6, "experiments")] {
        assert!(
            err.contains(&format!(
                "{n} {what} selected, {n} finished before (skipped), 0 to run"
            )),
            "{err}"
        );
    }
    let after = std::fs::metadata(runs.join(format!("{}/episode.gif", expected[0])))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after);

    // As Slurm would get them: the expert's attacks and the dataset, then the DT, then the attacks
    // on it.
    let mut dry = common.to_vec();
    dry.extend(["--slurm", "--dry-run"]);
    xtask_ok(&dry);
    let manifest = std::fs::read_to_string(out.join("slurm/manifest.tsv")).unwrap();
    let order: Vec<&str> = manifest
        .lines()
        .skip(1)
        .map(|l| l.split('\t').nth(1).unwrap())
        .collect();
    let mut want: Vec<&str> = expected[..3].iter().map(String::as_str).collect();
    want.extend(["half-cheetah.dt-dataset", "half-cheetah.dt"]);
    want.extend(expected[3..6].iter().map(String::as_str));
    assert_eq!(order, want, "{manifest}");
}
