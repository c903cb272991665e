//! `cargo xtask reproduce --profile table7-smoke` end to end: a throwaway victim, Table 7's three
//! stages (robust trainings fine-tuning it, fresh attacks on every agent, scoring evaluations),
//! every cell checked against the evaluation runs' own `summary.json`, the chain of run dirs
//! checked (each attack on its agent, each score on its attack), and a re-run checked to skip
//! every finished run.

mod common;

use common::{ReproduceDirs, read_json, strs, xtask_ok};
use serde_json::Value;
use std::path::Path;

const AGENTS: [(&str, &str); 4] = [
    ("BATTLE-ATLA", "battle-atla"),
    ("PAAD-ATLA", "paad-atla"),
    ("SARL-ATLA", "sarl-atla"),
    ("non-robust victim", "nonrobust"),
];
const ROBUST: [&str; 3] = ["battle", "pa-ad", "sa-rl"];
const METHODS: [&str; 3] = ["battle", "pa-ad", "sa-rl"];

fn eval_of(runs: &Path, id: &str) -> (f64, f64) {
    let s = read_json(&runs.join(id).join("summary.json"));
    (
        s["eval"]["return_mean"].as_f64().unwrap(),
        s["eval"]["return_std"].as_f64().unwrap(),
    )
}

#[test]
fn table7_smoke_reports_every_cell_from_its_chain_of_real_runs() {
    let d = ReproduceDirs::new();
    let (out, victims) = (&d.out, &d.victims);
    let owned = d.args("table7-smoke");
    let common = strs(&owned);
    let mut list = common.to_vec();
    list.push("--list");
    let ids = String::from_utf8_lossy(&xtask_ok(&list).stdout).into_owned();
    assert_eq!(ids.lines().count(), 3 + 12 + 16, "{ids}");
    let mut args = common.to_vec();
    args.extend(["--train-missing-victims", "600"]);
    xtask_ok(&args);
    let runs = out.join("runs");
    let summary = read_json(&out.join("summary.json"));
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(
        report.contains("## Table 7: robust agents under attack"),
        "{report}"
    );
    assert!(!report.contains("**Incomplete:**"), "{report}");

    // The robust agents start from the victim's full agent and go on training it.
    let updates = |dir: &Path| {
        read_json(&dir.join("victim/agent.json"))["updates"]
            .as_u64()
            .unwrap()
    };
    let init = updates(&victims.join("faucet-open"));
    for adversary in ROBUST {
        let dir = runs.join(format!("faucet-open.robust.{adversary}.s0"));
        let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
        assert!(
            config.contains(&format!("adversary = \"{adversary}\"")),
            "{config}"
        );
        assert!(config.contains("init = "), "{config}");
        assert!(
            updates(&dir) > init,
            "{adversary}: {} ≤ {init}",
            updates(&dir)
        );
    }

    let table = &summary["table7"]["tasks"][0];
    assert_eq!(table["task"], "faucet-open");
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for (row, (label, slug)) in rows.iter().zip(AGENTS) {
        assert_eq!(row["agent"], label);
        let victim = match slug {
            "nonrobust" => victims.join("faucet-open"),
            s => {
                let adversary = ROBUST[AGENTS.iter().position(|a| a.1 == s).unwrap()];
                runs.join(format!("faucet-open.robust.{adversary}.s0/victim"))
            }
        };
        let mut means = Vec::new();
        for m in METHODS {
            let attack = format!("faucet-open.manipulation.{m}.fb32.eps0.1.s0.vs-{slug}");
            // The attack ran on this agent; its score ran on this attack, by the task's reward.
            let a = read_json(&runs.join(&attack).join("summary.json"));
            assert_eq!(a["victim"], victim.display().to_string(), "{attack}");
            let score = format!("{attack}.score2");
            let s = read_json(&runs.join(&score).join("summary.json"));
            assert_eq!(s["score"], "task", "{score}");
            assert_eq!(s["attack"], runs.join(&attack).display().to_string());
            assert_eq!(s["eval"]["episodes"], 2);
            let (mean, std) = eval_of(&runs, &score);
            let cell = &row["attacks"][m];
            assert_eq!(cell["return_mean"].as_f64().unwrap(), mean, "{score}");
            assert_eq!(cell["return_std"].as_f64().unwrap(), std, "{score}");
            assert!(
                report.contains(&format!("{mean:.0} ± {std:.0}")),
                "{score}: {mean:.0} ± {std:.0} not in the report"
            );
            means.push(mean);
        }
        let avg = means.iter().sum::<f64>() / 3.0;
        assert!((row["avg"].as_f64().unwrap() - avg).abs() < 1e-9);
        let clean = format!("faucet-open.{slug}.s0.clean2");
        let c = read_json(&runs.join(&clean).join("summary.json"));
        assert_eq!(c["score"], "task");
        assert!(c["attack"].is_null());
        assert_eq!(
            row["clean"]["return_mean"].as_f64().unwrap(),
            eval_of(&runs, &clean).0
        );
    }
    // The paper's robust rows are beside ours (faucet-open, BATTLE-ATLA under BATTLE: 442 ± 167).
    assert!(report.contains("(paper 442 ± 167)"), "{report}");

    // A re-run finds everything finished.
    let o = xtask_ok(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    for (n, what) in [
        (7, "robust trainings and attacks on the non-robust victim"),
        (15, "attacks on the robust agents and first scores"),
        (9, "robust agents' scores under attack"),
    ] {
        assert!(
            err.contains(&format!(
                "{n} {what} selected, {n} finished before (skipped), 0 to run"
            )),
            "{err}"
        );
    }
    let again: Value = read_json(&out.join("summary.json"));
    assert_eq!(again["table7"], summary["table7"]);
    assert!(!report.contains("## Findings"), "{report}");

    // Hand-written findings (`OUT/FINDINGS.md`) go into the report verbatim, before its
    // settings; one too large is an error that leaves the report as it was.
    let findings = "## Findings\n\nThe fine-tune at ε = 0 keeps the skill (a note).\n";
    std::fs::write(out.join("FINDINGS.md"), findings).unwrap();
    let mut report_only = common.to_vec();
    report_only.push("--report-only");
    xtask_ok(&report_only);
    let with = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    let at = with.find(findings).unwrap_or_else(|| panic!("{with}"));
    assert!(at < with.find("## Settings").unwrap(), "{with}");
    std::fs::write(out.join("FINDINGS.md"), "x".repeat(300 << 10)).unwrap();
    let o = common::xtask(&report_only);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("findings are at most 256 KiB"), "{err}");
    assert_eq!(
        std::fs::read_to_string(out.join("REPORT.md")).unwrap(),
        with
    );
    std::fs::remove_file(out.join("FINDINGS.md")).unwrap();

    // As Slurm would get them (a dry run: the manifest only): the stages in order, each line
    // with the subcommand that resumes it (`-`: an evaluation starts over).
    let mut dry = common.to_vec();
    dry.extend(["--slurm", "--dry-run"]);
    let o = xtask_ok(&dry);
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing to submit"));
    let manifest = std::fs::read_to_string(out.join("slurm/manifest.tsv")).unwrap();
    let resumes: Vec<&str> = manifest
        .lines()
        .skip(1)
        .map(|l| l.split('\t').nth(3).unwrap())
        .collect();
    // Stage 1: the robust trainings, the non-robust victim's attacks and its clean score;
    // stage 2: the attacks on the robust agents, then the scores they need not wait for;
    // stage 3: the robust agents' scores under attack.
    let expected: Vec<&str> = std::iter::repeat_n("robust-train", 3)
        .chain(std::iter::repeat_n("attack", 3))
        .chain(std::iter::repeat_n("-", 1))
        .chain(std::iter::repeat_n("attack", 9))
        .chain(std::iter::repeat_n("-", 15))
        .collect();
    assert_eq!(resumes, expected, "{manifest}");
}
