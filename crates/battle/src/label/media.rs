//! The pictures of a query's segments on the labeling page.
//!
//! * **Sawyer tasks**: an animated GIF of the segment, drawn by `envs::render` from a scene
//!   posed to show each stored observation ([`envs::metaworld::replay`]: the hand and the arm at
//!   the observed hand position, the object at the layout and joint that explain the observed
//!   object point, the goal and the attack target as markers). The gripper's opening is not
//!   shown.
//! * **Other tasks** (pendulum, point-reach, cartpole-continuous): the pending file holds
//!   observations, not the simulator's state, and these tasks cannot be drawn by `envs::render`;
//!   the page shows an SVG plot of each observation (and action) dimension over the segment,
//!   on the same scale for both sides, with a cursor looping over the steps (for `pendulum` also
//!   the pole itself, from `atan2(sin θ, cos θ)`), and says so.

use envs::metaworld::{MetaWorld, Task};
use envs::render::{Camera, RenderConfig, Renderer, encode_gif};
use pbrl::PendingSegmentData;
use std::fmt::Write;

/// Hundredths of a second per frame of the animations (50 steps loop in 3 s).
pub const FRAME_CS: u16 = 6;
/// Size of the pictures (pixels).
pub const WIDTH: u32 = 320;
/// Height of the pictures (pixels).
pub const HEIGHT: u32 = 240;

/// A picture: its bytes and content type.
#[derive(Clone, Debug)]
pub struct Media {
    /// `image/gif` or `image/svg+xml`.
    pub content_type: &'static str,
    /// The bytes.
    pub bytes: Vec<u8>,
}

/// Errors of drawing a segment.
#[derive(Debug, thiserror::Error)]
pub enum MediaError {
    /// The stored observations do not fit the task.
    #[error("the segment's observations do not fit task `{task}`: {reason}")]
    Shape {
        /// The task.
        task: String,
        /// What is wrong.
        reason: String,
    },
    /// Drawing or encoding failed.
    #[error(transparent)]
    Render(#[from] envs::render::RenderError),
    /// The scene could not be posed.
    #[error(transparent)]
    Env(#[from] envs::EnvError),
}

/// Whether frames of `task` can be drawn (a Sawyer task).
pub fn can_draw(task: &str) -> bool {
    Task::from_name(task).is_some()
}

/// The picture of side `side` of a query whose segments are `segments` (see the module docs).
pub fn render(
    task: &str,
    attack_target: Option<[f64; 3]>,
    segments: &[PendingSegmentData; 2],
    side: usize,
) -> Result<Media, MediaError> {
    let seg = &segments[side.min(1)];
    if seg.obs.is_empty() {
        return Err(MediaError::Shape {
            task: task.into(),
            reason: "it has no steps".into(),
        });
    }
    match Task::from_name(task) {
        Some(t) => sawyer_gif(t, attack_target, seg),
        None => Ok(Media {
            content_type: "image/svg+xml",
            bytes: plot_svg(task, segments, side).into_bytes(),
        }),
    }
}

fn sawyer_gif(
    task: Task,
    attack_target: Option<[f64; 3]>,
    seg: &PendingSegmentData,
) -> Result<Media, MediaError> {
    if let Some(row) = seg.obs.iter().find(|r| r.len() != envs::metaworld::OBS_DIM) {
        return Err(MediaError::Shape {
            task: task.name().into(),
            reason: format!(
                "an observation has {} values, not {}",
                row.len(),
                envs::metaworld::OBS_DIM
            ),
        });
    }
    let mut env = MetaWorld::new(task, 0);
    if let Some(t) = attack_target {
        env = env.with_attack_target(t);
    }
    let rows: Vec<&[f32]> = seg.obs.iter().map(Vec::as_slice).collect();
    let fit = env.fit_observations(&rows)?;
    let mut renderer = Renderer::new(RenderConfig {
        camera: Camera::corner().with_size(WIDTH, HEIGHT),
        ..RenderConfig::default()
    })?;
    let mut frames = Vec::with_capacity(rows.len());
    for t in 0..rows.len() {
        env.pose_frame(&fit, t);
        frames.push(renderer.render(&env));
    }
    Ok(Media {
        content_type: "image/gif",
        bytes: encode_gif(&frames, FRAME_CS)?,
    })
}

/// Names of the plotted rows of a task, where known (else `obs[i]`, `act[i]`).
fn row_names(task: &str) -> &'static [&'static str] {
    match task {
        "pendulum" => &["cos θ", "sin θ", "θ̇", "torque"],
        _ => &[],
    }
}

/// The rows of the plot: (name, values per step) for each observation and action dimension.
fn series(task: &str, seg: &PendingSegmentData) -> Vec<(String, Vec<f64>)> {
    let dims = |rows: &[Vec<f32>]| rows.iter().map(Vec::len).max().unwrap_or(0);
    let mut out = Vec::new();
    for (kind, rows) in [("obs", &seg.obs), ("act", &seg.act)] {
        for d in 0..dims(rows) {
            let v = rows
                .iter()
                .map(|r| r.get(d).map_or(f64::NAN, |x| f64::from(*x)))
                .collect();
            let name = row_names(task)
                .get(out.len())
                .map_or_else(|| format!("{kind}[{d}]"), |n| format!("{n} ({kind}[{d}])"));
            out.push((name, v));
        }
    }
    out
}

/// An SVG plot of side `side`, scaled per dimension over both sides (see the module docs).
pub fn plot_svg(task: &str, segments: &[PendingSegmentData; 2], side: usize) -> String {
    let mine = series(task, &segments[side.min(1)]);
    let other = series(task, &segments[1 - side.min(1)]);
    let steps = segments[side.min(1)].obs.len().max(1);
    let pendulum = task == "pendulum" && mine.len() >= 3;
    let (w, h) = (WIDTH as f64, HEIGHT as f64);
    let left = if pendulum { 92.0 } else { 8.0 };
    let rows = mine.len().clamp(1, 12);
    let row_h = (h - 16.0) / rows as f64;
    let dur = steps as f64 * f64::from(FRAME_CS) / 100.0;
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' viewBox='0 0 {w} {h}' \
         font-family='sans-serif' font-size='10'><rect width='100%' height='100%' fill='#f7f9fc'/>"
    );
    let x_of = |t: f64, width: f64| left + 6.0 + t / (steps.max(2) - 1) as f64 * width;
    let plot_w = w - left - 14.0;
    for (r, (name, v)) in mine.iter().take(rows).enumerate() {
        let top = 8.0 + r as f64 * row_h;
        let all = v
            .iter()
            .chain(other.get(r).map(|o| o.1.as_slice()).unwrap_or(&[]))
            .copied()
            .filter(|x| x.is_finite());
        let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else if lo.is_finite() {
            (lo - 1.0, lo + 1.0)
        } else {
            (-1.0, 1.0)
        };
        let y_of = |x: f64| top + row_h - 4.0 - (x - lo) / (hi - lo) * (row_h - 8.0);
        let _ = write!(
            s,
            "<rect x='{:.1}' y='{top:.1}' width='{:.1}' height='{:.1}' fill='white' stroke='#ccd'/>",
            left + 4.0,
            plot_w + 4.0,
            row_h - 2.0
        );
        let mut path = String::new();
        for (t, x) in v.iter().enumerate() {
            if x.is_finite() {
                let cmd = if path.is_empty() { 'M' } else { 'L' };
                let _ = write!(path, "{cmd}{:.1},{:.1}", x_of(t as f64, plot_w), y_of(*x));
            }
        }
        let colour = if name.contains("act[") {
            "#b35806"
        } else {
            "#1f5fa8"
        };
        let _ = write!(
            s,
            "<path d='{path}' fill='none' stroke='{colour}' stroke-width='1.6'/>\
             <text x='{:.1}' y='{:.1}' fill='#333'>{name} [{lo:.2}, {hi:.2}]</text>",
            left + 8.0,
            top + 11.0
        );
    }
    // The cursor, looping over the steps.
    let xs: Vec<String> = (0..steps)
        .map(|t| format!("{:.1}", x_of(t as f64, plot_w)))
        .collect();
    let values = xs.join(";");
    let _ = write!(
        s,
        "<line y1='6' y2='{:.1}' stroke='#d62728' stroke-width='1.5'>\
         <animate attributeName='x1' values='{values}' dur='{dur:.2}s' calcMode='discrete' repeatCount='indefinite'/>\
         <animate attributeName='x2' values='{values}' dur='{dur:.2}s' calcMode='discrete' repeatCount='indefinite'/></line>",
        h - 6.0
    );
    if pendulum {
        // θ = atan2(sin θ, cos θ), 0 upright, counter-clockwise positive: SVG's rotate turns
        // clockwise, so the pole turns by −θ.
        let angles: Vec<String> = (0..steps)
            .map(|t| {
                let (c, sn) = (mine[0].1[t], mine[1].1[t]);
                let deg = -sn.atan2(c).to_degrees();
                format!(
                    "{:.1} 46 {:.1}",
                    if deg.is_finite() { deg } else { 0.0 },
                    h / 2.0
                )
            })
            .collect();
        let _ = write!(
            s,
            "<circle cx='46' cy='{cy:.1}' r='40' fill='white' stroke='#ccd'/>\
             <line x1='46' y1='{cy:.1}' x2='46' y2='{top:.1}' stroke='#333' stroke-width='6' stroke-linecap='round'>\
             <animateTransform attributeName='transform' type='rotate' values='{}' dur='{dur:.2}s' calcMode='discrete' repeatCount='indefinite'/></line>\
             <circle cx='46' cy='{cy:.1}' r='4' fill='#d62728'/>\
             <text x='6' y='{:.1}' fill='#333'>pole (up = goal)</text>",
            angles.join(";"),
            h / 2.0 + 56.0,
            cy = h / 2.0,
            top = h / 2.0 - 34.0,
        );
    }
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(obs: Vec<Vec<f32>>) -> PendingSegmentData {
        let act = obs.iter().map(|_| vec![0.5]).collect();
        PendingSegmentData {
            start: Some(3),
            obs,
            act,
        }
    }

    #[test]
    fn classic_segments_are_plotted_on_a_shared_scale() {
        let a = seg((0..5).map(|t| vec![1.0, 0.0, t as f32]).collect());
        let b = seg((0..5).map(|t| vec![0.0, 1.0, -(t as f32)]).collect());
        let pair = [a, b];
        let m = render("pendulum", None, &pair, 0).unwrap();
        assert_eq!(m.content_type, "image/svg+xml");
        let svg = String::from_utf8(m.bytes).unwrap();
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(svg.contains("θ̇ (obs[2]) [-4.00, 4.00]"), "{svg}");
        assert!(svg.contains("animateTransform") && svg.contains("torque (act[0])"));
        let other =
            String::from_utf8(render("point-reach", None, &pair, 1).unwrap().bytes).unwrap();
        assert!(!other.contains("animateTransform") && other.contains("obs[2] [-4.00, 4.00]"));
        assert!(render("pendulum", None, &[seg(vec![]), seg(vec![])], 0).is_err());
    }

    #[test]
    fn sawyer_segments_are_drawn_as_gifs() {
        use envs::{Env, Info};
        let mut env = MetaWorld::new(Task::DrawerOpen, 0);
        let (mut obs, mut info) = (vec![0.0; 39], Info::new());
        env.reset(Some(1), &mut obs, &mut info).unwrap();
        let mut rows = Vec::new();
        for _ in 0..4 {
            env.step(&[0.5, 0.5, 0.0, -1.0], &mut obs, &mut info)
                .unwrap();
            rows.push(obs.clone());
        }
        let pair = [seg(rows.clone()), seg(rows)];
        let m = render("drawer-open", None, &pair, 1).unwrap();
        assert_eq!(m.content_type, "image/gif");
        assert!(m.bytes.starts_with(b"GIF89a"));
        let bad = [seg(vec![vec![0.0; 3]]), seg(vec![vec![0.0; 3]])];
        assert!(matches!(
            render("drawer-open", None, &bad, 0),
            Err(MediaError::Shape { .. })
        ));
    }
}
