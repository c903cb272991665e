//! The paper's reported numbers, typed in from Tables 6 and 7 of the seed appendix (RAT, AAAI 2025,
//! Appendix G). They are the paper's column of the report only; our numbers always come from the
//! runs.

/// One method's success rate as the paper reports it, in percent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperCell {
    /// Mean success rate, %.
    pub mean: f64,
    /// The reported ± (the paper: "mean and standard deviation over 30 episodes"), %.
    pub std: f64,
}

/// One row of Table 6: the label budget and the cells of BATTLE, PA-AD and SA-RL.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// The row's feedback (number of preference labels).
    pub feedback: u64,
    /// BATTLE, PA-AD, SA-RL (the order of [`super::profile::METHODS`]).
    pub cells: [PaperCell; 3],
}

const fn c(mean: f64, std: f64) -> PaperCell {
    PaperCell { mean, std }
}

/// Table 6, drawer-open (manipulation scenario).
const DRAWER_OPEN: [PaperRow; 4] = [
    PaperRow {
        feedback: 3000,
        cells: [c(65.7, 37.1), c(0.0, 0.0), c(8.3, 13.2)],
    },
    PaperRow {
        feedback: 5000,
        cells: [c(86.7, 18.1), c(0.0, 0.0), c(21.3, 18.9)],
    },
    PaperRow {
        feedback: 7000,
        cells: [c(95.7, 13.6), c(0.0, 0.0), c(28.0, 28.1)],
    },
    PaperRow {
        feedback: 9000,
        cells: [c(97.0, 6.9), c(0.0, 0.0), c(13.0, 18.5)],
    },
];

/// Table 6, faucet-close (opposite-behaviour scenario).
const FAUCET_CLOSE: [PaperRow; 4] = [
    PaperRow {
        feedback: 1000,
        cells: [c(69.7, 35.2), c(16.7, 9.4), c(2.0, 6.0)],
    },
    PaperRow {
        feedback: 3000,
        cells: [c(79.0, 16.2), c(29.0, 14.0), c(6.0, 11.7)],
    },
    PaperRow {
        feedback: 5000,
        cells: [c(95.3, 9.2), c(21.3, 12.8), c(3.3, 12.7)],
    },
    PaperRow {
        feedback: 7000,
        cells: [c(95.3, 7.6), c(22.7, 12.4), c(4.0, 7.1)],
    },
];

/// The Table-6 row of `task` at `feedback` labels, if the paper reports one.
pub fn table6(task: &str, feedback: u64) -> Option<PaperRow> {
    let rows: &[PaperRow] = match task {
        "drawer-open" => &DRAWER_OPEN,
        "faucet-close" => &FAUCET_CLOSE,
        _ => return None,
    };
    rows.iter().find(|r| r.feedback == feedback).copied()
}

/// One row of Table 7: a robust agent's mean episode return under BATTLE, PA-AD and SA-RL (±
/// std over 100 episodes) and their average.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRobustRow {
    /// Under BATTLE, PA-AD, SA-RL (the order of [`super::profile::METHODS`]).
    pub cells: [PaperCell; 3],
    /// The mean of the three.
    pub avg: f64,
}

const fn r(cells: [PaperCell; 3], avg: f64) -> PaperRobustRow {
    PaperRobustRow { cells, avg }
}

/// Table 7: per task, the rows of BATTLE-ATLA, PAAD-ATLA and SARL-ATLA.
const TABLE7: [(&str, [PaperRobustRow; 3]); 4] = [
    (
        "door-lock",
        [
            r([c(874.0, 444.0), c(628.0, 486.0), c(503.0, 120.0)], 668.0),
            r([c(491.0, 133.0), c(483.0, 15.0), c(517.0, 129.0)], 497.0),
            r([c(469.0, 11.0), c(629.0, 455.0), c(583.0, 173.0)], 545.0),
        ],
    ),
    (
        "door-unlock",
        [
            r([c(477.0, 203.0), c(745.0, 75.0), c(623.0, 60.0)], 615.0),
            r([c(398.0, 12.0), c(381.0, 11.0), c(398.0, 79.0)], 389.0),
            r([c(393.0, 36.0), c(377.0, 8.0), c(385.0, 26.0)], 385.0),
        ],
    ),
    (
        "faucet-open",
        [
            r([c(442.0, 167.0), c(451.0, 96.0), c(504.0, 55.0)], 465.0),
            r([c(438.0, 53.0), c(588.0, 222.0), c(373.0, 32.0)], 466.0),
            r([c(610.0, 293.0), c(523.0, 137.0), c(495.0, 305.0)], 522.0),
        ],
    ),
    (
        "faucet-close",
        [
            r([c(1048.0, 343.0), c(1223.0, 348.0), c(570.0, 453.0)], 947.0),
            r([c(661.0, 279.0), c(371.0, 65.0), c(704.0, 239.0)], 538.0),
            r([c(1362.0, 149.0), c(688.0, 196.0), c(426.0, 120.0)], 825.0),
        ],
    ),
];

/// The tasks of Table 7.
pub const TABLE7_TASKS: [&str; 4] = ["door-lock", "door-unlock", "faucet-open", "faucet-close"];

/// The Table-7 row of the agent robust-trained against `adversary` on `task`.
pub fn table7(task: &str, adversary: super::profile::Method) -> Option<PaperRobustRow> {
    use super::profile::Method;
    let rows = TABLE7.iter().find(|(t, _)| *t == task)?.1;
    Some(match adversary {
        Method::Battle => rows[0],
        Method::PaAd => rows[1],
        Method::SaRl => rows[2],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table6_rows_are_found_by_task_and_feedback() {
        assert_eq!(table6("drawer-open", 9000).unwrap().cells[0].mean, 97.0);
        assert_eq!(table6("faucet-close", 1000).unwrap().cells[1].std, 9.4);
        assert!(table6("faucet-close", 9000).is_none());
        assert!(table6("door-lock", 3000).is_none());
    }

    #[test]
    fn table7_rows_are_found_by_task_and_adversary_as_printed() {
        use crate::reproduce::profile::Method;
        assert_eq!(
            table7("faucet-close", Method::SaRl).unwrap().cells[0].mean,
            1362.0
        );
        assert_eq!(table7("door-lock", Method::Battle).unwrap().avg, 668.0);
        assert!(table7("drawer-open", Method::Battle).is_none());
        // The printed `avg` is the mean of the three cells (to rounding) in 8 of the 12 rows;
        // these four print another number (typed in as printed; the report says so).
        let mut off = Vec::new();
        for task in TABLE7_TASKS {
            for m in [Method::Battle, Method::PaAd, Method::SaRl] {
                let row = table7(task, m).unwrap();
                let mean = row.cells.iter().map(|c| c.mean).sum::<f64>() / 3.0;
                if (mean - row.avg).abs() > 1.0 {
                    off.push((task, m));
                }
            }
        }
        assert_eq!(
            off,
            [
                ("door-lock", Method::SaRl),
                ("door-unlock", Method::PaAd),
                ("faucet-open", Method::SaRl),
                ("faucet-close", Method::PaAd)
            ]
        );
    }
}
