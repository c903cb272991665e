//! Metrics files of a run: any serializable rows as `metrics.csv` and `metrics.jsonl`, both
//! rewritten atomically, so a killed run leaves complete files up to its last row.

use crate::RunDir;
use crate::intention::{METRICS_CSV, METRICS_JSONL};
use serde::Serialize;
use serde_json::Value;

/// Writes `rows` (structs of scalar fields; nested structs are `#[serde(flatten)]`ed) as CSV, with
/// a header of the first row's keys in sorted order and empty cells for absent or null values, and
/// as JSONL, one object per line.
pub fn write_rows<T: Serialize>(run: &RunDir, rows: &[T]) -> crate::Result<()> {
    let serialize = |e: serde_json::Error| crate::Error::Serialize {
        what: "a metrics row".to_owned(),
        message: e.to_string(),
    };
    let values: Vec<serde_json::Map<String, Value>> = rows
        .iter()
        .map(|r| match serde_json::to_value(r) {
            Ok(Value::Object(m)) => Ok(m),
            Ok(other) => Err(crate::Error::Serialize {
                what: "a metrics row".to_owned(),
                message: format!("expected a struct, got `{other}`"),
            }),
            Err(e) => Err(serialize(e)),
        })
        .collect::<crate::Result<_>>()?;
    let header: Vec<&String> = values
        .first()
        .map(|m| m.keys().collect())
        .unwrap_or_default();
    let mut csv = header
        .iter()
        .map(|k| k.as_str())
        .collect::<Vec<_>>()
        .join(",");
    csv.push('\n');
    let mut jsonl = String::new();
    for m in &values {
        let cells: Vec<String> = header
            .iter()
            .map(|k| match m.get(*k) {
                None | Some(Value::Null) => String::new(),
                Some(Value::String(s)) => s.clone(),
                Some(v) => v.to_string(),
            })
            .collect();
        csv.push_str(&cells.join(","));
        csv.push('\n');
        jsonl.push_str(&serde_json::to_string(m).map_err(serialize)?);
        jsonl.push('\n');
    }
    run.write_atomic(METRICS_CSV, csv.as_bytes())?;
    run.write_atomic(METRICS_JSONL, jsonl.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Row {
        step: u64,
        rate: f64,
        note: Option<&'static str>,
    }

    #[test]
    fn rows_become_csv_and_jsonl() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path().join("r"), false).unwrap();
        let rows = [
            Row {
                step: 10,
                rate: 0.5,
                note: None,
            },
            Row {
                step: 20,
                rate: 1.0,
                note: Some("x"),
            },
        ];
        write_rows(&run, &rows).unwrap();
        let csv = std::fs::read_to_string(run.path().join(METRICS_CSV)).unwrap();
        assert_eq!(csv, "note,rate,step\n,0.5,10\nx,1.0,20\n");
        let jsonl = std::fs::read_to_string(run.path().join(METRICS_JSONL)).unwrap();
        let last: Value = serde_json::from_str(jsonl.lines().nth(1).unwrap()).unwrap();
        assert_eq!(
            (last["step"].as_u64(), last["note"].as_str()),
            (Some(20), Some("x"))
        );
        write_rows::<Row>(&run, &[]).unwrap();
        assert_eq!(
            std::fs::read_to_string(run.path().join(METRICS_CSV)).unwrap(),
            "\n"
        );
    }
}
