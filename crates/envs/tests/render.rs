//! The software renderer on the manipulation tasks: what is drawn, that it moves with the
//! scene, determinism, the camera's projection, and the PNG / GIF files.

use envs::metaworld::visual::{ATTACK_TARGET_COLOUR, GRIPPER_COLOUR, OBJECT_MOVING_COLOUR};
use envs::metaworld::{ATTACK_TARGET, world};
use envs::render::{
    Camera, Frame, GifWriter, RenderConfig, RenderError, Renderer, read_gif, read_png, write_png,
};
use envs::{Env, Geometry, Info, MetaWorld, Shape, Task, Visual, VisualPose, VisualRole};

const BACKGROUND: [u8; 3] = envs::render::DEFAULT_BACKGROUND;

fn reset(task: Task, seed: u64) -> (MetaWorld, Vec<f32>) {
    let mut env = MetaWorld::new(task, seed);
    let mut obs = vec![0.0; envs::metaworld::OBS_DIM];
    env.reset(Some(seed), &mut obs, &mut Info::new()).unwrap();
    (env, obs)
}

fn renderer() -> Renderer {
    Renderer::new(RenderConfig::default()).unwrap()
}

fn shapes(env: &MetaWorld) -> Vec<Shape> {
    let mut out = Vec::new();
    env.visual_shapes(&mut out);
    out
}

fn draw(r: &mut Renderer, shapes: &[Shape]) -> Frame {
    let mut frame = Frame::filled(1, 1, [0; 3]);
    r.render_shapes(shapes, &mut frame);
    frame
}

/// Pixels that change when the shapes of `role` are left out: how much of them is visible.
fn visible_pixels(r: &mut Renderer, all: &[Shape], role: VisualRole) -> usize {
    let full = draw(r, all);
    let without: Vec<Shape> = all.iter().filter(|s| s.role != role).copied().collect();
    full.count_differing(&draw(r, &without))
}

#[test]
fn every_task_is_drawn_with_its_table_arm_gripper_object_and_markers_visible() {
    let mut r = renderer();
    let n = 320 * 240;
    for task in Task::ALL {
        let (env, _) = reset(task, 0);
        let all = shapes(&env);
        let frame = draw(&mut r, &all);
        let drawn = frame.count_not(BACKGROUND);
        // Measured at seed 0: 54–58 % of the image drawn; visible: the table 32–36 %, the arm
        // 16–17 %, the gripper 654–746 px, the object 538 (faucet) – 5940 (door) px, the two
        // markers 148–188 px.
        assert!(drawn > n / 2, "{task:?}: only {drawn} of {n} pixels drawn");
        let table = visible_pixels(&mut r, &all, VisualRole::Scenery);
        let gripper = visible_pixels(&mut r, &all, VisualRole::Gripper);
        let object = visible_pixels(&mut r, &all, VisualRole::Object);
        let markers = visible_pixels(&mut r, &all, VisualRole::Marker);
        let arm = visible_pixels(&mut r, &all, VisualRole::Arm);
        assert!(table > n / 4, "{task:?}: table {table} px");
        assert!(gripper > 400, "{task:?}: gripper {gripper} px");
        assert!(object > 400, "{task:?}: object {object} px");
        assert!(markers > 100, "{task:?}: markers {markers} px");
        assert!(arm > n / 10, "{task:?}: arm {arm} px");
    }
}

#[test]
fn scene_shapes_have_every_role_and_no_physics_helpers() {
    let (env, _) = reset(Task::DrawerOpen, 0);
    let all = shapes(&env);
    let count = |role| all.iter().filter(|s| s.role == role).count();
    // Table top and four walls; gripper base and two claws; case (5 boxes) and drawer (5 boxes
    // and 3 handle capsules); attack target and goal.
    assert_eq!(count(VisualRole::Scenery), 5);
    assert_eq!(count(VisualRole::Gripper), 3);
    assert_eq!(count(VisualRole::Object), 13);
    assert_eq!(count(VisualRole::Marker), 2);
    // The end-stop probe (a 5 mm ball) and the stop boxes (1 cm cubes) are hidden.
    for s in &all {
        match s.geometry {
            Geometry::Sphere { radius } => assert!(radius > 0.01, "{s:?}"),
            Geometry::Cuboid { half_extents } => {
                assert!(half_extents != [0.01; 3], "{s:?}")
            }
            _ => {}
        }
    }
    let target = all
        .iter()
        .find(|s| s.colour == ATTACK_TARGET_COLOUR)
        .unwrap();
    assert_eq!(target.pose.position, ATTACK_TARGET);
    // The target marker stands out from every other shape's colour (the arm's red links too).
    for s in all.iter().filter(|s| s.colour != ATTACK_TARGET_COLOUR) {
        let d: f32 = (0..3)
            .map(|k| (s.colour[k] - ATTACK_TARGET_COLOUR[k]).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(d > 0.5, "{:?} is close to the target's colour", s.colour);
    }
    let capsules = all
        .iter()
        .filter(|s| matches!(s.geometry, Geometry::Capsule { .. }))
        .count();
    assert_eq!(capsules, 3);
    assert!(all.iter().any(|s| s.colour == OBJECT_MOVING_COLOUR));
    assert!(all.iter().any(|s| s.colour == GRIPPER_COLOUR));
}

#[test]
fn shapes_follow_the_bodies_before_any_physics_step() {
    let (mut env, _) = reset(Task::FaucetOpen, 3);
    let to = [0.2, 0.55, 0.3];
    env.set_hand(to);
    let base = shapes(&env)
        .into_iter()
        .find(|s| {
            s.role == VisualRole::Gripper
                && s.geometry
                    == Geometry::Cuboid {
                        half_extents: world::GRIPPER_BASE_HALF.map(f64::from),
                    }
        })
        .expect("the gripper base is drawn");
    for (k, to) in to.iter().enumerate() {
        let expected = to + f64::from(world::GRIPPER_BASE_OFFSET[k]);
        assert!(
            (base.pose.position[k] - expected).abs() < 1e-6,
            "axis {k}: {:?} vs {expected}",
            base.pose.position
        );
    }
}

#[test]
fn pixels_change_as_the_hand_moves() {
    let mut r = renderer();
    let (mut env, _) = reset(Task::WindowOpen, 1);
    let mut obs = vec![0.0; envs::metaworld::OBS_DIM];
    let mut info = Info::new();
    let before = r.render(&env);
    let hand_before = env.world().hand_pos();
    // 25 steps of full +x: the mocap moves 25 cm, the hand follows with its spring's lag.
    for _ in 0..25 {
        env.step(&[1.0, 0.0, 0.0, 0.0], &mut obs, &mut info)
            .unwrap();
    }
    let hand_after = env.world().hand_pos();
    assert!(hand_after[0] - hand_before[0] > 0.15, "{hand_after:?}");
    let after = r.render(&env);
    let changed = before.count_differing(&after);
    assert!(changed > 1000, "only {changed} pixels changed");
    // The change is the robot's: without the gripper and the arm the scene does not change at
    // all (the hand stays clear of the window; table, window and markers stay put).
    let strip = |env: &MetaWorld| -> Vec<Shape> {
        shapes(env)
            .into_iter()
            .filter(|s| !matches!(s.role, VisualRole::Gripper | VisualRole::Arm))
            .collect()
    };
    let (mut env2, _) = reset(Task::WindowOpen, 1);
    let still = draw(&mut r, &strip(&env2));
    for _ in 0..25 {
        env2.step(&[1.0, 0.0, 0.0, 0.0], &mut obs, &mut info)
            .unwrap();
    }
    let moved = draw(&mut r, &strip(&env2));
    assert_eq!(still.count_differing(&moved), 0);
}

#[test]
fn same_seed_same_pixels_other_seed_other_pixels() {
    let episode = |seed: u64| {
        let mut r = renderer();
        let (mut env, mut obs) = reset(Task::DrawerOpen, seed);
        let mut info = Info::new();
        let mut policy = envs::metaworld::expert_policy(Task::DrawerOpen);
        let mut frames = vec![r.render(&env)];
        for t in 1..=60 {
            let a = policy(&obs);
            env.step(&a, &mut obs, &mut info).unwrap();
            if t % 20 == 0 {
                frames.push(r.render(&env));
            }
        }
        frames
    };
    let a = episode(7);
    let b = episode(7);
    assert_eq!(a.len(), 4);
    for (i, (fa, fb)) in a.iter().zip(&b).enumerate() {
        assert!(fa == fb, "frame {i} differs between two runs of seed 7");
    }
    // The drawer's x is drawn from [−0.1, 0.1] at reset: another seed moves it.
    let c = episode(8);
    assert!(a[0].count_differing(&c[0]) > 200);
}

#[test]
fn the_camera_projects_known_points_where_the_pinhole_model_says() {
    let cam = Camera::corner();
    let p = cam.project(cam.target).unwrap();
    assert!(
        (p[0] - 160.0).abs() < 1e-9 && (p[1] - 120.0).abs() < 1e-9,
        "{p:?}"
    );
    // A point 0.1 m right of and 0.05 m above the target, at the target's depth.
    let (right, up, forward) = cam.axes();
    let d: f64 = (0..3)
        .map(|k| (cam.target[k] - cam.eye[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let q: [f64; 3] = std::array::from_fn(|k| cam.target[k] + 0.1 * right[k] + 0.05 * up[k]);
    let f = 120.0 / (0.5 * cam.fov_y_deg).to_radians().tan();
    assert_eq!(f, cam.focal_px());
    let pq = cam.project(q).unwrap();
    assert!((pq[0] - (160.0 + f * 0.1 / d)).abs() < 1e-9, "{pq:?}");
    assert!((pq[1] - (120.0 - f * 0.05 / d)).abs() < 1e-9, "{pq:?}");
    assert!((pq[2] - d).abs() < 1e-9);
    // Behind the camera: not projected.
    let behind: [f64; 3] = std::array::from_fn(|k| cam.eye[k] - forward[k]);
    assert!(cam.project(behind).is_none());
}

#[test]
fn a_sphere_is_drawn_where_its_centre_projects() {
    let mut r = renderer();
    let centre = [0.3, 0.8, 0.2];
    let ball = Shape {
        pose: VisualPose::at(centre),
        geometry: Geometry::Sphere { radius: 0.05 },
        colour: [0.0, 0.0, 1.0],
        role: VisualRole::Marker,
    };
    let frame = draw(&mut r, &[ball]);
    let p = Camera::corner().project(centre).unwrap();
    let (x, y) = (p[0] as u32, p[1] as u32);
    let at = frame.pixel(x, y);
    assert!(
        at[2] > 100 && at[0] < 30 && at[1] < 30,
        "{at:?} at ({x}, {y})"
    );
    // Its radius in pixels is about f·r/depth ≈ 12 here: 25 pixels off is background.
    assert_eq!(frame.pixel(x + 25, y), BACKGROUND);
    assert_eq!(frame.pixel(x, y - 25), BACKGROUND);
    let drawn = frame.count_not(BACKGROUND);
    let radius = Camera::corner().focal_px() * 0.05 / p[2];
    let disc = std::f64::consts::PI * radius * radius;
    assert!(
        (drawn as f64 - disc).abs() < 0.15 * disc,
        "{drawn} pixels, disc of {disc:.0}"
    );
}

#[test]
fn png_round_trips_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let (env, _) = reset(Task::FaucetClose, 2);
    let frame = renderer().render(&env);
    let path = dir.path().join("scene.png");
    write_png(&path, &frame).unwrap();
    let back = read_png(&path).unwrap();
    assert_eq!((back.width(), back.height()), (320, 240));
    assert!(back == frame, "decoded PNG differs");
    // Overwriting replaces the file and leaves no temporary file behind.
    write_png(&path, &Frame::filled(4, 2, [1, 2, 3])).unwrap();
    assert_eq!(read_png(&path).unwrap(), Frame::filled(4, 2, [1, 2, 3]));
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names, ["scene.png"]);
}

#[test]
fn gif_round_trips_with_its_frames_and_delays() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("episode.gif");
    let mut r = renderer();
    let (mut env, mut obs) = reset(Task::DrawerClose, 4);
    let mut info = Info::new();
    let mut policy = envs::metaworld::expert_policy(Task::DrawerClose);
    let mut gif = GifWriter::create(&path, 320, 240, 5).unwrap();
    let mut frames = Vec::new();
    for _ in 0..3 {
        let f = r.render(&env);
        gif.add_frame(&f).unwrap();
        frames.push(f);
        for _ in 0..30 {
            let a = policy(&obs);
            env.step(&a, &mut obs, &mut info).unwrap();
        }
    }
    // A frame with few colours gets an exact palette.
    let mut flat = Frame::filled(320, 240, [10, 200, 30]);
    flat.pixels_mut()[..3 * 320 * 100].fill(250);
    gif.add_frame(&flat).unwrap();
    frames.push(flat);
    assert!(!path.exists(), "the GIF appears only when finished");
    gif.finish().unwrap();
    let back = read_gif(&path).unwrap();
    assert_eq!(back.len(), 4);
    for (i, ((decoded, delay), original)) in back.iter().zip(&frames).enumerate() {
        assert_eq!(*delay, 5);
        assert_eq!((decoded.width(), decoded.height()), (320, 240));
        let err: u64 = decoded
            .pixels()
            .iter()
            .zip(original.pixels())
            .map(|(a, b)| u64::from(a.abs_diff(*b)))
            .sum();
        let mean = err as f64 / original.pixels().len() as f64;
        // NeuQuant's 256-colour palette: mean error under 3 levels of 255.
        assert!(mean < 3.0, "frame {i}: mean abs error {mean:.2}");
        if i == 3 {
            assert!(decoded == original, "the 2-colour frame is exact");
        }
    }
}

#[test]
fn unfinished_or_failed_writes_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.gif");
    let mut gif = GifWriter::create(&path, 8, 8, 4).unwrap();
    gif.add_frame(&Frame::filled(8, 8, [0; 3])).unwrap();
    let err = gif.add_frame(&Frame::filled(8, 9, [0; 3])).unwrap_err();
    assert!(matches!(err, RenderError::FrameSize { .. }), "{err}");
    assert!(err.to_string().contains("8×9"), "{err}");
    drop(gif);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

    let missing = dir.path().join("no/such/dir/a.png");
    let err = write_png(&missing, &Frame::filled(2, 2, [0; 3])).unwrap_err();
    assert!(matches!(err, RenderError::Io { .. }), "{err}");
    assert!(err.to_string().contains("no/such/dir"), "{err}");
    let empty = GifWriter::create(dir.path().join("b.gif"), 8, 8, 4).unwrap();
    assert!(
        empty
            .finish()
            .unwrap_err()
            .to_string()
            .contains("no frames")
    );
    assert!(GifWriter::create(dir.path().join("c.gif"), 70_000, 8, 4).is_err());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    assert!(Frame::from_rgb(2, 2, vec![0; 11]).is_err());
}
