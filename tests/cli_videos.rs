//! Evaluation videos: headless MP4s of chosen episodes, one frame per action; without ffmpeg
//! (or a GL context) the evaluation says so once and completes anyway.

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
    assert_eq!(info, format!("320,240,{}", actions + 1), "width,height,frames");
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
