//! `pushbench export`: an evaluation's audit log in the formats other tools open. `rosbag2`:
//! a ROS 2 bag (`runs::export`), its images rendered here (the renderer is linked in the
//! binary only).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use runs::replay::{Replay, ReplaySource};

/// Image size of `--images` (a quarter of a video frame: a bag holds them uncompressed).
pub const IMAGE_WIDTH: usize = 320;
/// Image size of `--images`.
pub const IMAGE_HEIGHT: usize = 240;

#[derive(Subcommand, Debug)]
pub enum ExportCommand {
    /// A ROS 2 bag (rosbag2 directory, MCAP storage, CDR messages of standard types) of an
    /// evaluation's episodes, replayed from its audit log (every step's hashes checked).
    ///
    /// Examples:
    ///   pushbench export rosbag2 runs/dqn-s0/eval/audit.mcap --out runs/dqn-s0/bag
    ///   pushbench export rosbag2 runs/dqn-s0/eval/audit.mcap --out bag --episodes 0-4,12 --images
    #[command(verbatim_doc_comment)]
    Rosbag2(Rosbag2Args),
}

#[derive(Args, Debug)]
pub struct Rosbag2Args {
    /// The evaluation's audit log (audit.mcap from `pushbench eval`).
    pub audit: PathBuf,
    /// The bag directory to create (refused if it exists).
    #[arg(long)]
    pub out: PathBuf,
    /// Episode ids to export, comma-separated, ranges allowed (`0-4,12`; default: all).
    #[arg(long, value_delimiter = ',')]
    pub episodes: Vec<String>,
    /// Add `/pushbench/camera/image` (sensor_msgs/msg/Image, rgb8, 320×240): each state
    /// re-rendered through the episode's actual camera and light (needs a GL context).
    #[arg(long)]
    pub images: bool,
    /// Exit 0 when the log holds some asked-for episode only in part (cut short): the complete
    /// ones are exported either way, and the incomplete ones named.
    #[arg(long)]
    pub allow_incomplete: bool,
    /// The panel the log was made with (default: the log's `panel_path`; its hash must match).
    #[arg(long)]
    pub panel: Option<PathBuf>,
    /// The scene (default: the log's `scene`; its sha256 must match).
    #[arg(long)]
    pub scene: Option<PathBuf>,
}

/// `3`, `0-4`: the ids a `--episodes` item names.
fn parse_ids(items: &[String]) -> Result<Option<Vec<u64>>> {
    if items.is_empty() {
        return Ok(None);
    }
    let mut ids = Vec::new();
    for item in items.iter().map(|s| s.trim()).filter(|s| !s.is_empty()) {
        let num = |s: &str| -> Result<u64> {
            s.trim().parse().with_context(|| format!("--episodes: `{item}` is not an id or a range A-B"))
        };
        match item.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    bail!("--episodes: range `{item}` is empty");
                }
                ids.extend(a..=b);
            }
            None => ids.push(num(item)?),
        }
    }
    Ok(Some(ids))
}

/// Renders states through the episode's actual camera (`PushEnv::view`).
struct Camera {
    renderer: Option<sim::FrameRenderer>,
}

impl runs::export::FrameSource for Camera {
    fn frame(
        &mut self,
        replay: &mut Replay<'_>,
    ) -> Result<(u32, u32, Vec<u8>), Box<dyn std::error::Error + Send + Sync>> {
        let renderer = match &mut self.renderer {
            Some(r) => r,
            none => none.insert(sim::FrameRenderer::new(replay.env().sim(), IMAGE_WIDTH, IMAGE_HEIGHT)?),
        };
        renderer.set_view(&replay.env().view())?;
        let rgb = renderer.render(replay.sim_mut())?.to_vec();
        Ok((IMAGE_WIDTH as u32, IMAGE_HEIGHT as u32, rgb))
    }
}

pub fn run(cmd: &ExportCommand) -> Result<()> {
    let ExportCommand::Rosbag2(args) = cmd;
    let opts = runs::export::ExportOptions {
        source: ReplaySource {
            audit: args.audit.clone(),
            panel: args.panel.clone(),
            scene: args.scene.clone(),
        },
        out: args.out.clone(),
        episodes: parse_ids(&args.episodes)?,
    };
    let mut camera = Camera { renderer: None };
    let frames: Option<&mut dyn runs::export::FrameSource> =
        if args.images { Some(&mut camera) } else { None };
    let summary = runs::export::export_rosbag2(&opts, frames)
        .with_context(|| format!("exporting {} to {}", args.audit.display(), args.out.display()))?;
    let messages: u64 = summary.bag.messages.values().sum();
    println!(
        "written: {} ({} episode{}, {} steps, {messages} messages on {} topics)",
        summary.bag.dir.display(),
        summary.episodes.len(),
        if summary.episodes.len() == 1 { "" } else { "s" },
        summary.steps,
        summary.bag.messages.len()
    );
    if !summary.incomplete.is_empty() {
        let ids: Vec<String> = summary.incomplete.iter().map(u64::to_string).collect();
        let what = format!(
            "{} holds episode{} {} only in part (the log was cut short); exported the {} complete ones",
            args.audit.display(),
            if ids.len() == 1 { "" } else { "s" },
            ids.join(", "),
            summary.episodes.len()
        );
        if args.allow_incomplete {
            eprintln!("note: {what}");
        } else {
            bail!("{what} (--allow-incomplete accepts that)");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_ids;

    #[test]
    fn ids_and_ranges() {
        let items = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        assert_eq!(parse_ids(&items(&["0-2", "7"])).unwrap(), Some(vec![0, 1, 2, 7]));
        assert_eq!(parse_ids(&[]).unwrap(), None);
        assert!(parse_ids(&items(&["x"])).is_err());
        assert!(parse_ids(&items(&["3-1"])).is_err());
    }
}
