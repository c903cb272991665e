//! [`Task`]: the eight Meta-World v2 tasks, their names and reset ranges.

/// The Meta-World v2 tasks implemented here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Task {
    /// `door-lock`: press the lock lever down.
    DoorLock,
    /// `door-unlock`: swing the hanging lock lever up.
    DoorUnlock,
    /// `drawer-open`: pull the drawer fully open.
    DrawerOpen,
    /// `drawer-close`: push the 15 cm-open drawer shut.
    DrawerClose,
    /// `faucet-open`: turn the faucet handle to +90°.
    FaucetOpen,
    /// `faucet-close`: turn the faucet handle to −90°.
    FaucetClose,
    /// `window-open`: slide the window pane fully open (+x).
    WindowOpen,
    /// `window-close`: slide the open window pane shut (−x).
    WindowClose,
}

impl Task {
    /// Every implemented task, in registry order.
    pub const ALL: [Task; 8] = [
        Task::DoorLock,
        Task::DoorUnlock,
        Task::DrawerOpen,
        Task::DrawerClose,
        Task::FaucetOpen,
        Task::FaucetClose,
        Task::WindowOpen,
        Task::WindowClose,
    ];

    /// The registry name (`drawer-open`, …).
    pub fn name(self) -> &'static str {
        match self {
            Task::DoorLock => "door-lock",
            Task::DoorUnlock => "door-unlock",
            Task::DrawerOpen => "drawer-open",
            Task::DrawerClose => "drawer-close",
            Task::FaucetOpen => "faucet-open",
            Task::FaucetClose => "faucet-close",
            Task::WindowOpen => "window-open",
            Task::WindowClose => "window-close",
        }
    }

    /// The task called `name`, if implemented.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Hand position the reset settles at (`hand_init_pos`).
    pub fn hand_init(self) -> [f64; 3] {
        match self {
            Task::DoorLock | Task::DoorUnlock | Task::DrawerOpen | Task::DrawerClose => {
                [0.0, 0.6, 0.2]
            }
            Task::FaucetOpen | Task::FaucetClose | Task::WindowOpen | Task::WindowClose => {
                [0.0, 0.4, 0.2]
            }
        }
    }

    /// Mocap bounds `(hand_low, hand_high)`.
    pub fn hand_bounds(self) -> ([f64; 3], [f64; 3]) {
        match self {
            Task::DrawerOpen | Task::DrawerClose | Task::WindowOpen | Task::WindowClose => {
                ([-0.5, 0.4, 0.05], [0.5, 1.0, 0.5])
            }
            Task::DoorLock | Task::DoorUnlock | Task::FaucetOpen | Task::FaucetClose => {
                ([-0.5, 0.4, -0.15], [0.5, 1.0, 0.5])
            }
        }
    }

    /// Range `(obj_low, obj_high)` the object position `P` is drawn from at reset.
    pub fn object_bounds(self) -> ([f64; 3], [f64; 3]) {
        match self {
            Task::DoorLock | Task::DoorUnlock => ([-0.1, 0.8, 0.15], [0.1, 0.85, 0.15]),
            Task::DrawerOpen | Task::DrawerClose => ([-0.1, 0.9, 0.0], [0.1, 0.9, 0.0]),
            Task::FaucetOpen => ([-0.05, 0.8, 0.0], [0.05, 0.85, 0.0]),
            Task::FaucetClose => ([-0.1, 0.8, 0.0], [0.1, 0.85, 0.0]),
            Task::WindowOpen => ([-0.1, 0.7, 0.16], [0.1, 0.9, 0.16]),
            Task::WindowClose => ([0.0, 0.75, 0.2], [0.0, 0.9, 0.2]),
        }
    }
}
