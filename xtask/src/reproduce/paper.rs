//! The paper's reported numbers, typed in from Table 6 of the seed appendix (RAT, AAAI 2025,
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
}
