//! Videos that show the decision: headless MP4s of chosen episodes, one frame per state,
//! replayed from the audit log (any logged episode, after the fact, refused when the log's
//! hashes do not replay), with a text overlay and the perceived-pose ghost; contact sheets in
//! the report. Without ffmpeg (or a GL context) an evaluation says so once and completes anyway.
//! Checked with the tools' own readers: ffprobe for the MP4s, the png crate for stills.

mod common;

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pushbench-video-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `pushbench ARGS` run from the repository root.
fn pushbench(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pushbench"));
    c.current_dir(root()).args(args);
    c
}

/// `pushbench eval` of the scripted policy on the smoke panel with `flags`, into `out`.
fn scripted_eval(flags: &[&str], out: &std::path::Path) -> Command {
    let mut c = pushbench(&["eval", "--policy", "scripted", "--panel", "panels/smoke.toml"]);
    c.args(flags).arg("--out").arg(out);
    c
}

fn have(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn eval_films_the_chosen_episodes_frame_per_action() {
    if !have("ffmpeg") || !have("ffprobe") {
        common::cannot_run(
            "cli_videos",
            "PUSHBENCH_SKIP_VIDEO",
            "no ffmpeg/ffprobe (./dev test as root installs ffmpeg and Mesa's EGL)",
        );
        return;
    }
    let out = tmp("films");
    let o = scripted_eval(&["--videos", "1", "--video-conditions", "nominal"], &out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    let video = out.join("videos/nominal-seed1000.mp4");
    assert!(!err.contains("no evaluation videos"), "rendering unavailable here: {err}");
    let bytes = std::fs::read(&video).unwrap();
    assert_eq!(&bytes[4..8], b"ftyp", "an MP4 file");
    assert!(!out.join("videos/friction-x0.3-seed1000.mp4").exists(), "only the chosen condition");
    // One frame at reset and one per action: the episode's length + 1.
    let r = pushbench(&["rollout", "--policy", "scripted", "--seeds", "1000", "--summary"]).output().unwrap();
    let text = String::from_utf8_lossy(&r.stdout);
    let actions: usize = text.lines().next().unwrap().split_whitespace().nth(3).unwrap().parse().unwrap();
    let probe = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=nb_read_frames,width,height",
            "-of",
            "csv=p=0",
        ])
        .arg(&video)
        .output()
        .unwrap();
    let info = String::from_utf8_lossy(&probe.stdout).trim().to_string();
    assert_eq!(info, format!("640,480,{}", actions + 1), "width,height,frames");
    // The frames are not blank: the picture has more than one colour.
    let frame = out.join("frame.rgb");
    let f = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-i"])
        .arg(&video)
        .args(["-frames:v", "1", "-f", "rawvideo", "-pix_fmt", "rgb24"])
        .arg(&frame)
        .status()
        .unwrap();
    assert!(f.success());
    let px = std::fs::read(&frame).unwrap();
    let distinct: std::collections::BTreeSet<&[u8]> = px.chunks(3).collect();
    assert!(distinct.len() > 20, "a rendered scene, not a blank frame ({} colours)", distinct.len());
}

#[test]
fn without_ffmpeg_the_evaluation_says_so_and_completes() {
    let out = tmp("no-ffmpeg");
    let empty = tmp("empty-path");
    std::fs::create_dir_all(&empty).unwrap();
    let o = scripted_eval(&["--videos", "2"], &out).env("PATH", &empty).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches("no evaluation videos").count(), 1, "said once: {err}");
    assert!(out.join("metrics.json").exists());
    let bad = scripted_eval(&["--videos", "1", "--video-conditions", "moon"], &tmp("bad")).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no condition 'moon'"));
}

/// True when videos can be made here; otherwise fails the test unless opted out.
fn can_film(test: &str) -> bool {
    if have("ffmpeg") && have("ffprobe") {
        return true;
    }
    common::cannot_run(
        test,
        "PUSHBENCH_SKIP_VIDEO",
        "no ffmpeg/ffprobe (./dev test as root installs ffmpeg and Mesa's EGL)",
    );
    false
}

/// `ffprobe`'s width,height,frame count of an MP4.
fn probe(video: &std::path::Path) -> String {
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=width,height,nb_read_frames", "-of", "csv=p=0"])
        .arg(video)
        .output()
        .unwrap();
    assert!(
        probe.status.success(),
        "ffprobe {}: {}",
        video.display(),
        String::from_utf8_lossy(&probe.stderr)
    );
    String::from_utf8_lossy(&probe.stdout).trim().to_string()
}

/// The scripted policy's audit log on the smoke panel (one per test: tests run in parallel).
fn scripted_log(name: &str) -> PathBuf {
    let out = tmp(name);
    let o = scripted_eval(&[], &out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out.join("audit.mcap")
}

/// The id, seed and step count of every episode of a log, from the audit crate's reader.
fn episodes(log: &std::path::Path) -> Vec<(u64, u64, String, usize)> {
    let f = audit::read_audit(log).unwrap();
    audit::episodes(&f.transitions).into_iter().map(|e| (e.id, e.seed, e.condition, e.steps)).collect()
}

/// A decoded PNG: width, height, RGB bytes.
fn decode_png(path: &std::path::Path) -> (usize, usize, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    buf.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, buf)
}

/// `pushbench video LOG --episode ID --out OUT FLAGS`.
fn video(log: &std::path::Path, episode: u64, out: &std::path::Path, flags: &[&str]) -> std::process::Output {
    let mut c = pushbench(&["video"]);
    c.arg(log).args(["--episode", &episode.to_string(), "--out"]).arg(out).args(flags);
    c.output().unwrap()
}

/// `pushbench video LOG --episode ID --out PNG FLAGS`, decoded.
fn still(
    log: &std::path::Path,
    episode: u64,
    flags: &[&str],
    png: &std::path::Path,
) -> (usize, usize, Vec<u8>) {
    let o = video(log, episode, png, flags);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    decode_png(png)
}

/// Pixels (x, y) where two frames of the same size differ.
fn differing(a: &[u8], b: &[u8], width: usize) -> Vec<(usize, usize)> {
    assert_eq!(a.len(), b.len());
    a.chunks(3)
        .zip(b.chunks(3))
        .enumerate()
        .filter(|(_, (p, q))| p != q)
        .map(|(i, _)| (i % width, i / width))
        .collect()
}

fn centroid(px: &[(usize, usize)]) -> (f64, f64) {
    let n = px.len() as f64;
    (px.iter().map(|p| p.0 as f64).sum::<f64>() / n, px.iter().map(|p| p.1 as f64).sum::<f64>() / n)
}

#[test]
fn video_rerenders_any_logged_episode_after_the_fact() {
    if !can_film("video_rerenders_any_logged_episode_after_the_fact") {
        return;
    }
    let log = scripted_log("rerender");
    let eps = episodes(&log);
    let (id, _, _, steps) = eps.iter().find(|e| e.2 == "friction-x0.3").unwrap().clone();
    let out = log.parent().unwrap().join("again.mp4");
    let o = video(&log, id, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // One frame at reset and one per logged transition.
    assert_eq!(probe(&out), format!("640,480,{}", steps + 1), "width,height,frames");
    // An episode the log does not have is refused, naming it.
    let o = pushbench(&["video"]).arg(&log).args(["--episode", "999999"]).output().unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no episode 999999"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn the_overlay_is_drawn_in_its_band_and_nowhere_else() {
    if !can_film("the_overlay_is_drawn_in_its_band_and_nowhere_else") {
        return;
    }
    let log = scripted_log("overlay");
    let (id, ..) = episodes(&log)[0].clone();
    let dir = log.parent().unwrap();
    let with = still(&log, id, &["--frame", "5", "--no-ghost"], &dir.join("with.png"));
    let without = still(&log, id, &["--frame", "5", "--no-ghost", "--no-overlay"], &dir.join("without.png"));
    assert_eq!((with.0, with.1), (640, 480));
    let diff = differing(&with.2, &without.2, with.0);
    // Text of four lines at 16 px: thousands of pixels, all in the top band.
    assert!(diff.len() > 2000, "the overlay changed only {} pixels", diff.len());
    let lowest = diff.iter().map(|p| p.1).max().unwrap();
    assert!(lowest < 100, "the overlay reached row {lowest}, below its band");
    // The rest of the frame is the scene, pixel for pixel.
    assert!(with.2[100 * 640 * 3..] == without.2[100 * 640 * 3..]);
}

#[test]
fn the_ghost_coincides_with_the_block_at_nominal_and_moves_with_the_camera_shift() {
    if !can_film("the_ghost_coincides_with_the_block_at_nominal_and_moves_with_the_camera_shift") {
        return;
    }
    let log = scripted_log("ghost");
    let eps = episodes(&log);
    let id = |cond: &str| eps.iter().find(|e| e.2 == cond && e.1 == 1000).unwrap().0;
    let dir = log.parent().unwrap();
    let frame = |cond: &str, ghost: bool| {
        let name = format!("{cond}-{ghost}.png");
        let mut flags = vec!["--frame", "0", "--no-overlay"];
        if !ghost {
            flags.push("--no-ghost");
        }
        still(&log, id(cond), &flags, &dir.join(name)).2
    };
    let (nominal_plain, shift_plain) = (frame("nominal", false), frame("camera-shift-2cm", false));
    // A camera offset changes only what the robot sees: the true scene at reset is the same.
    assert!(nominal_plain == shift_plain, "the true scenes differ at reset");
    // The block, by its colour (rgba 0.8 0.3 0.2, lit): where the true object is on screen.
    let block: Vec<(usize, usize)> = nominal_plain
        .chunks(3)
        .enumerate()
        .filter(|(_, p)| i16::from(p[0]) - i16::from(p[1]) > 60 && i16::from(p[0]) - i16::from(p[2]) > 80)
        .map(|(i, _)| (i % 640, i / 640))
        .collect();
    assert!(block.len() > 200, "the block is not on screen ({} pixels)", block.len());
    let b = centroid(&block);
    let nominal = differing(&frame("nominal", true), &nominal_plain, 640);
    let shifted = differing(&frame("camera-shift-2cm", true), &shift_plain, 640);
    assert!(
        nominal.len() > 200 && shifted.len() > 200,
        "ghost pixels: {} / {}",
        nominal.len(),
        shifted.len()
    );
    let (n, s) = (centroid(&nominal), centroid(&shifted));
    // At nominal the perceived pose is the true one: the ghost wraps the block (its centre
    // within a few pixels of the block's lit top face: the ghost's side faces show in
    // perspective, and it is drawn 2 mm larger).
    let off = (n.0 - b.0).hypot(n.1 - b.1);
    assert!(off < 4.0, "nominal ghost at {n:?}, block at {b:?}: {off:.1} px apart");
    // 2 cm of camera shift is about 14 px at 640×480 from 0.6 m with fovy 60°.
    let moved = (s.0 - b.0).hypot(s.1 - b.1);
    eprintln!("ghost centre: nominal {off:.1} px from the block, camera-shift {moved:.1} px");
    assert!(moved > 10.0, "camera-shift ghost at {s:?}, block at {b:?}: moved only {moved:.1} px");
}

#[test]
fn a_log_whose_hashes_do_not_replay_is_refused_naming_the_step() {
    if !can_film("a_log_whose_hashes_do_not_replay_is_refused_naming_the_step") {
        return;
    }
    let log = scripted_log("tamper");
    let (id, ..) = episodes(&log)[1].clone();
    // A modified copy, written by the audit crate's own writer (a valid MCAP, not a damaged one).
    let file = audit::read_audit(&log).unwrap();
    let tampered = log.with_file_name("tampered.mcap");
    let mut w = audit::AuditWriter::create(&tampered, &file.metadata).unwrap();
    for (r, &t) in file.transitions.iter().zip(&file.transition_log_times) {
        let mut r = r.clone();
        if r.episode == id && r.step == 7 {
            r.obs_hash = "0123456789abcdef".into();
        }
        w.write_transition(&r, t).unwrap();
    }
    w.finish().unwrap();
    let out = log.with_file_name("tampered.mp4");
    let o = video(&tampered, id, &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a tampered log was filmed");
    assert!(
        err.contains(&format!("episode {id}")) && err.contains("at step 7") && err.contains("obs_hash"),
        "{err}"
    );
    assert!(!out.exists(), "nothing is written for a refused episode");
    // The untouched episodes of the same copy still replay.
    let (other, ..) = episodes(&log)[0].clone();
    let ok = video(&tampered, other, &out, &[]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
}

#[test]
fn continuous_policies_get_videos() {
    if !can_film("continuous_policies_get_videos") {
        return;
    }
    let dir = tmp("td3");
    std::fs::create_dir_all(&dir).unwrap();
    // configs/td3.toml shrunk to seconds.
    let mut table: toml::Table =
        std::fs::read_to_string(root().join("configs/td3.toml")).unwrap().parse().unwrap();
    table.insert("total_timesteps".into(), 300.into());
    table.insert("learning_starts".into(), 100.into());
    table.insert("batch_size".into(), 32.into());
    for key in ["actor_hidden", "critic_hidden"] {
        table.insert(key.into(), toml::Value::Array(vec![16.into(), 16.into()]));
    }
    let config = dir.join("td3-small.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    let run = dir.join("run");
    let o = pushbench(&["train", "--config"])
        .arg(&config)
        .args(["--seed", "0", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let eval = eval_filming_the_shift(&run);
    let log = eval.join("audit.mcap");
    let f = audit::read_audit(&log).unwrap();
    assert!(
        f.transitions.iter().all(|r| r.action.is_some() && r.critic_q.is_some()),
        "a continuous log with critics"
    );
    let steps = episodes(&log).iter().find(|e| e.2 == "camera-shift-2cm" && e.1 == 1000).unwrap().3;
    assert_eq!(probe(&eval.join("videos/camera-shift-2cm-seed1000.mp4")), format!("640,480,{}", steps + 1));
}

#[test]
fn the_report_draws_a_contact_sheet_per_table_and_links_it() {
    if !can_film("the_report_draws_a_contact_sheet_per_table_and_links_it") {
        return;
    }
    let dir = tmp("sheet");
    let run = dir.join("dqn");
    let train = pushbench(&[
        "train",
        "--config",
        "tests/fixtures/tiny-dqn.toml",
        "--seed",
        "3",
        "--total-timesteps",
        "600",
        "--out",
    ])
    .arg(&run)
    .output()
    .unwrap();
    assert!(train.status.success(), "{}", String::from_utf8_lossy(&train.stderr));
    let eval = pushbench(&["eval", "--checkpoint"])
        .arg(&run)
        .args(["--panel", "panels/smoke.toml", "--out"])
        .arg(run.join("eval"))
        .output()
        .unwrap();
    assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
    let out = dir.join("report");
    let o = pushbench(&["report"]).arg(&run).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sheet = out.join("contact_sheet.png");
    let (w, h, px) = decode_png(&sheet);
    // Three conditions of first/last frames (256×192 each) for one variant.
    assert!(w >= 2 * 256 && h >= 3 * 192, "{w}×{h}");
    let distinct: std::collections::BTreeSet<&[u8]> = px.chunks(3).collect();
    assert!(distinct.len() > 100, "a drawn sheet, not a blank one ({} colours)", distinct.len());
    let md = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(md.contains("[contact_sheet.png](contact_sheet.png)"), "{md}");
    // Without audit logs (a published copy has none) there is no sheet, and the report says so.
    let copy = dir.join("copy");
    let o = pushbench(&["report"]).arg(&run).arg("--out").arg(&copy).arg("--publish").output().unwrap();
    assert!(o.status.success());
    let bare = dir.join("bare");
    let o = pushbench(&["report"]).arg(copy.join("runs")).arg("--out").arg(&bare).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no contact sheet"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!bare.join("contact_sheet.png").exists());
}

/// A pixel policy's video shows its own view instead of the ghost (it perceives no pose): its
/// frames re-rendered through the episode's actual camera, stacked as its environment stacked
/// them. Every re-rendered stack must hash to the frames its evaluation logged, so a view drawn
/// through the nominal camera under camera-shift-2cm, or stacked in another order, fails.
#[test]
fn a_pixel_policys_video_shows_its_own_view_as_its_evaluation_logged_it() {
    if !can_film("a_pixel_policys_video_shows_its_own_view_as_its_evaluation_logged_it") {
        return;
    }
    let dir = tmp("pixels");
    let run = dir.join("run");
    let o = pushbench(&["train", "--config", "tests/fixtures/tiny-dqn-pixels.toml", "--seed", "0", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let eval = eval_filming_the_shift(&run);
    let log = eval.join("audit.mcap");
    let (id, _, _, steps) = episodes(&log)
        .into_iter()
        .find(|e| e.2 == "camera-shift-2cm" && e.1 == 1000)
        .expect("a shifted episode");
    assert_eq!(probe(&eval.join("videos/camera-shift-2cm-seed1000.mp4")), format!("640,480,{}", steps + 1));

    let o = video(&log, id, &dir.join("shift.mp4"), &[]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let n = steps + 1;
    assert!(
        stdout.contains(&format!(
            "agent's view: {n} of {n} re-rendered frame stacks match the log's pixels_hash"
        )),
        "{stdout}"
    );
    // The inset is drawn: its white frame (2 px around the enlarged view) in the right part.
    let (w, h, rgb) = still(&log, id, &["--frame", "5", "--no-overlay"], &dir.join("shift.png"));
    assert_eq!((w, h), (640, 480));
    let white = rgb.chunks(3).enumerate().filter(|(i, p)| i % w >= w / 2 && *p == [240, 240, 240]).count();
    assert!(white >= 1000, "{white} white frame pixels in the right half");
}

/// `pushbench eval` of the checkpoint in `run` on the smoke panel, filming the first seed of
/// camera-shift-2cm, into `run/eval` (returned).
fn eval_filming_the_shift(run: &std::path::Path) -> PathBuf {
    let eval = run.join("eval");
    let o = pushbench(&["eval", "--checkpoint"])
        .arg(run)
        .args([
            "--panel",
            "panels/smoke.toml",
            "--videos",
            "1",
            "--video-conditions",
            "camera-shift-2cm",
            "--out",
        ])
        .arg(&eval)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    eval
}
