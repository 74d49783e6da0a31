//! Images of push-v1 through the actual camera, on MuJoCo's real renderer (Mesa's software EGL
//! here): a camera shift moves the picture by the pixels the pinhole model predicts, a lighting
//! change alters the image and not one byte of the state, and the same state renders the same
//! bytes. Fails where no GL context can be made, unless PUSHBENCH_SKIP_VIDEO=1.

#[path = "../../../tests/common/mod.rs"]
mod common;

use gym::{ActionRef, Env};
use task::{ActionSet, Condition, PushEnv, Start};

const W: usize = 320;
const H: usize = 240;

fn env() -> PushEnv {
    PushEnv::with_scene(sim::Sim::load_default().unwrap(), ActionSet::Planar9).unwrap()
}

/// A renderer for `env`, or `None` (after `cannot_run`) where there is no GL context.
fn renderer(env: &PushEnv, test: &str) -> Option<sim::FrameRenderer> {
    match sim::FrameRenderer::new(env.sim(), W, H) {
        Ok(r) => Some(r),
        Err(e) => {
            common::cannot_run(test, "PUSHBENCH_SKIP_VIDEO", &format!("no offscreen GL context: {e}"));
            None
        }
    }
}

/// The block at the table centre, the gripper out of the picture's middle, the goal away.
fn start() -> Start {
    let mut s = PushEnv::draw_start(1000, &Condition::nominal());
    s.object_pos = [0.0, 0.0, s.object_pos[2]];
    s.object_yaw = 0.0;
    s.gripper = [0.15, 0.15, s.gripper[2]];
    s.goal = [-0.15, -0.1];
    s
}

/// Column and row centroid of the block's pixels (its lit red: red well above green; the table
/// and its light are near-neutral, the goal green, the gripper grey).
fn block_centroid(rgb: &[u8]) -> (f64, f64, usize) {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        let (r, g, b) = (f64::from(px[0]), f64::from(px[1]), f64::from(px[2]));
        if r > 120.0 && r - g > 45.0 && r - b > 70.0 {
            sx += (i % W) as f64;
            sy += (i / W) as f64;
            n += 1;
        }
    }
    (sx / n.max(1) as f64, sy / n.max(1) as f64, n)
}

#[test]
fn a_camera_shift_moves_the_picture_by_the_pinhole_displacement() {
    let mut e = env();
    let Some(mut r) = renderer(&e, "a_camera_shift_moves_the_picture_by_the_pinhole_displacement") else {
        return;
    };
    e.reset_to(&start(), &Condition::nominal(), 1000).unwrap();
    let nominal = e.render(&mut r).unwrap().to_vec();
    let shifted_cond = Condition { camera_translation: [0.02, 0.0, 0.0], ..Condition::nominal() };
    e.reset_to(&start(), &shifted_cond, 1000).unwrap();
    let shifted = e.render(&mut r).unwrap().to_vec();
    assert_ne!(nominal, shifted, "the shift moves the picture");
    let (x0, y0, n0) = block_centroid(&nominal);
    let (x1, y1, n1) = block_centroid(&shifted);
    assert!(n0 > 100 && n1 > 100, "the block is in both pictures: {n0} and {n1} pixels");
    // Pinhole: the camera 0.02 m to +x moves the block's top face (z = 0.05, 0.55 m below the
    // camera) by −0.02·f/0.55 pixels, f = (H/2)/tan(fovy/2) with fovy = 60°.
    let f = (H as f64 / 2.0) / 30f64.to_radians().tan();
    let expected = -0.02 * f / 0.55;
    assert!((x1 - x0 - expected).abs() < 1.0, "moved {:.2} px, expected {expected:.2}", x1 - x0);
    assert!((y1 - y0).abs() < 0.5, "no vertical move: {:.2}", y1 - y0);
    // And the state the agent sees is the calibration model's, not the picture's.
    assert_eq!(e.view().camera_pos.map(|p| (p[0] * 1e6).round()), Some(20_000.0));
}

#[test]
fn a_lighting_change_alters_the_image_and_not_one_byte_of_the_state() {
    let (mut lit, mut dim) = (env(), env());
    let Some(mut r) = renderer(&lit, "a_lighting_change_alters_the_image_and_not_one_byte_of_the_state")
    else {
        return;
    };
    let dark = Condition {
        name: "dim-tilted".into(),
        light_diffuse_scale: 0.4,
        light_ambient_scale: 0.5,
        light_dir: Some([0.4, 0.0, -1.0]),
        ..Condition::nominal()
    };
    let (mut a, mut b) = (lit.reset(7, &Condition::nominal()).unwrap(), dim.reset(7, &dark).unwrap());
    for t in 0..25 {
        assert_eq!(a, b, "step {t}: the observation is bit-identical");
        assert_eq!(lit.sim().state_hash(), dim.sim().state_hash(), "step {t}");
        let (bright, dark) = (lit.render(&mut r).unwrap().to_vec(), dim.render(&mut r).unwrap().to_vec());
        assert_ne!(bright, dark, "step {t}: the light changes the picture");
        let mean = |img: &[u8]| img.iter().map(|&v| f64::from(v)).sum::<f64>() / img.len() as f64;
        assert!(mean(&dark) < mean(&bright) - 10.0, "step {t}: {} vs {}", mean(&dark), mean(&bright));
        let action = ActionRef::Index(t % 9);
        (a, b) = (lit.step(action).unwrap().obs, dim.step(action).unwrap().obs);
    }
}

#[test]
fn the_same_state_renders_the_same_bytes() {
    let mut e = env();
    let Some(mut r) = renderer(&e, "the_same_state_renders_the_same_bytes") else { return };
    let cond =
        Condition { camera_rotation_deg: [0.0, 0.0, 3.0], light_diffuse_scale: 0.7, ..Condition::nominal() };
    e.reset(11, &cond).unwrap();
    for t in 0..5 {
        e.step(ActionRef::Index(t + 1)).unwrap();
    }
    let first = e.render(&mut r).unwrap().to_vec();
    assert_eq!(first.len(), W * H * 3);
    assert_eq!(e.render(&mut r).unwrap(), &first[..], "rendered twice");
    let mut fresh = renderer(&e, "the_same_state_renders_the_same_bytes").unwrap();
    assert_eq!(e.render(&mut fresh).unwrap(), &first[..], "by a fresh renderer");
    // A view back at nominal renders the nominal picture again: nothing of a view lingers.
    let nominal_env = {
        let mut n = env();
        n.reset_to(&start(), &Condition::nominal(), 0).unwrap();
        n.render(&mut fresh).unwrap().to_vec()
    };
    let mut again = env();
    again.reset_to(&start(), &Condition::nominal(), 0).unwrap();
    assert_eq!(again.render(&mut r).unwrap(), &nominal_env[..]);
}

#[test]
fn bad_views_are_named_errors() {
    for (cond, field) in [
        (Condition { light_diffuse_scale: -0.1, ..Condition::nominal() }, "light_diffuse_scale"),
        (Condition { light_ambient_scale: f64::NAN, ..Condition::nominal() }, "light_ambient_scale"),
        (Condition { light_dir: Some([0.0; 3]), ..Condition::nominal() }, "light_dir"),
        (Condition { light_dir: Some([f64::INFINITY, 0.0, -1.0]), ..Condition::nominal() }, "light_dir"),
    ] {
        let err = env().reset(0, &cond).unwrap_err().to_string();
        assert!(err.contains(field), "{field}: {err}");
    }
    let bad = sim::View { light_diffuse_scale: -1.0, ..sim::View::nominal() };
    assert!(bad.validate().unwrap_err().to_string().contains("light_diffuse_scale"));
}

/// Stacked frames, oldest first: at reset the first frame fills every slot; after a step the
/// newest frame is the last slot and the others move one slot older. Each slot is the frame a
/// single-frame observer sees.
#[test]
fn pixel_observations_stack_the_last_frames_oldest_first() {
    use task::pixels::{PixelConfig, PixelObserver};
    let mut e = env();
    let config = PixelConfig { width: 48, height: 40, frames: 3 };
    let mut stacked = match PixelObserver::new(&e, config) {
        Ok(o) => o,
        Err(err) => {
            common::cannot_run(
                "pixel_observations_stack_the_last_frames_oldest_first",
                "PUSHBENCH_SKIP_VIDEO",
                &err.to_string(),
            );
            return;
        }
    };
    let mut single = PixelObserver::new(&e, PixelConfig { frames: 1, ..config }).unwrap();
    let slot = |obs: &[u8], k: usize| -> Vec<u8> {
        obs.chunks_exact(9).flat_map(|px| px[3 * k..3 * k + 3].to_vec()).collect()
    };
    e.reset(5, &Condition::nominal()).unwrap();
    let first = stacked.reset(&mut e).unwrap().to_vec();
    let frame0 = single.reset(&mut e).unwrap().to_vec();
    assert_eq!(first.len(), 48 * 40 * 9);
    assert!((0..3).all(|k| slot(&first, k) == frame0), "reset fills every slot with the first frame");
    let mut frames = vec![frame0];
    for t in 0..4 {
        e.step(ActionRef::Index(1)).unwrap(); // push_pos_x: the gripper moves every step
        let obs = stacked.observe(&mut e).unwrap().to_vec();
        frames.push(single.observe(&mut e).unwrap().to_vec());
        let n = frames.len();
        let want = |k: usize| frames[(n + k).saturating_sub(3)].clone();
        assert!(
            (0..3).all(|k| slot(&obs, k) == want(k)),
            "step {t}: slots are the last 3 frames, oldest first"
        );
    }
    assert!(frames[0] != frames[4], "the gripper moved in the picture");
}

#[test]
fn pixel_configs_that_cannot_be_rendered_are_named_errors() {
    use task::pixels::{PixelConfig, PixelObserver};
    let e = env();
    let err = PixelObserver::new(&e, PixelConfig { frames: 0, ..PixelConfig::default() }).unwrap_err();
    assert!(err.to_string().contains("frames must be at least 1"), "{err}");
    for (width, height) in [(0, 64), (64, 0), (641, 64), (64, 481)] {
        let err = PixelObserver::new(&e, PixelConfig { width, height, frames: 3 }).unwrap_err().to_string();
        assert!(err.contains(&format!("{width}×{height}")) && err.contains("640×480"), "{err}");
    }
}

/// Proprioception is the gripper's own sensing, read from the state observation by name.
#[test]
fn proprioception_is_the_grippers_own_fields() {
    use task::pixels::{proprio_dim, proprioception};
    let mut e = env();
    let state =
        e.reset(3, &Condition { camera_translation: [0.02, 0.0, 0.0], ..Condition::nominal() }).unwrap();
    let p = proprioception(&state);
    assert_eq!((p.len(), proprio_dim()), (9, 9));
    assert_eq!(&p[..6], &state[..6], "grip_pos, grip_vel");
    assert_eq!(&p[6..], &state[18..21], "contact, grip_load, finger_gap");
    let nominal = e.reset(3, &Condition::nominal()).unwrap();
    assert_eq!(proprioception(&nominal), p, "a camera offset does not reach it");
}

/// The renderer names itself (vendor / renderer / version), for an image result's identity.
#[test]
fn the_renderer_names_its_gl_vendor_renderer_and_version() {
    let e = env();
    let Some(mut r) = renderer(&e, "the_renderer_names_its_gl_vendor_renderer_and_version") else { return };
    let identity = r.gl_identity().expect("GL strings of a current context");
    let parts: Vec<&str> = identity.split(" / ").collect();
    assert!(parts.len() == 3 && parts.iter().all(|p| !p.trim().is_empty()), "{identity}");
    eprintln!("renderer: {identity}");
}

/// The pixel environment's observation is the proprioception, then the stacked frames as
/// `f32`, the frames the renderer draws in this thread byte for byte, on whichever thread the
/// environment is stepped.
#[test]
fn the_pixel_environment_observes_proprioception_and_the_frames_the_renderer_draws() {
    use task::pixels::{PixelConfig, PixelObserver, PixelPushEnv, proprio_dim, proprioception};
    let config = PixelConfig { width: 32, height: 24, frames: 2 };
    let mut pixel_env = match PixelPushEnv::new(env(), config) {
        Ok(p) => p,
        Err(err) => {
            let test = "the_pixel_environment_observes_proprioception_and_the_frames_the_renderer_draws";
            common::cannot_run(test, "PUSHBENCH_SKIP_VIDEO", &err.to_string());
            return;
        }
    };
    let mut state_env = env();
    let mut observer = PixelObserver::new(&state_env, config).unwrap();
    let layout = pixel_env.obs_layout();
    assert_eq!((layout.vector, layout.len()), (proprio_dim(), proprio_dim() + 32 * 24 * 6));
    let condition = Condition { camera_translation: [0.01, -0.01, 0.0], ..Condition::nominal() };
    let obs = pixel_env.reset(9, &condition).unwrap();
    let state = state_env.reset(9, &condition).unwrap();
    let want = |state: &[f32], stacked: &[u8]| {
        let mut v = proprioception(state);
        v.extend(stacked.iter().map(|&b| f32::from(b)));
        v
    };
    assert_eq!(obs, want(&state, observer.reset(&mut state_env).unwrap()));
    // Stepped on another thread, as the pipelined collector does.
    let (pixel_env, steps) = std::thread::spawn(move || {
        let steps: Vec<_> = (0..3).map(|_| pixel_env.step(ActionRef::Index(1)).unwrap()).collect();
        (pixel_env, steps)
    })
    .join()
    .unwrap();
    for step in steps {
        let s = state_env.step(ActionRef::Index(1)).unwrap();
        assert_eq!((step.reward, step.info.end), (s.reward, s.info.end));
        assert_eq!(step.obs, want(&s.obs, observer.observe(&mut state_env).unwrap()));
    }
    assert_eq!(pixel_env.state_env().sim().path(), state_env.sim().path());
}
