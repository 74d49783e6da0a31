//! Videos that show the decision: episodes of an evaluation's audit log, replayed from it
//! (`runs::replay`: seed, condition, logged actions, every step's hashes checked) and rendered
//! headless from the `overhead` camera, one frame per state (the 25 Hz control rate, so the
//! video plays in real time), streamed as raw RGB to `ffmpeg` (libx264, yuv420p).
//!
//! Each frame carries what the policy did and believed: the perceived object pose
//! (`obj_pos_seen`, `obj_yaw_seen`) as a translucent blue ghost box in the scene, and a text
//! band (`overlay.rs`) with the condition, the step, the action that led to the frame, its Q
//! (max-Q, or each critic's Q), the reward and TD error of that transition, and the events
//! (contact, collision, force spike, success). A pixel policy perceives no pose, so its videos
//! show its own view instead of the ghost: its frames re-rendered through the episode's actual
//! camera and light at its size, stacked as its environment stacked them, and each stack's hash
//! compared with the one its evaluation logged (the inset's caption says whether they match;
//! frames depend on the renderer, so another GL renderer may draw them differently).
//! Replaying the log, not the policy, is what films
//! continuous policies like discrete ones, and what lets `pushbench video` film any logged
//! episode after the fact: a log that does not replay to its own hashes is refused.
//!
//! Where no GL context can be made, or `ffmpeg` or the font is missing, an evaluation says so
//! once and goes on without videos; `pushbench video` fails with the reason.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use anyhow::{Context, Result, bail};
use clap::Args;
use runs::replay::{AuditLog, LoggedEpisode, Replay, ReplaySource};

use crate::overlay::{BLUE, CYAN, DIM, GREEN, GREY, Image, MAGENTA, ORANGE, RED, Span, Typeface, WHITE};

/// Frame size of videos.
pub const WIDTH: usize = 640;
/// Frame size of videos.
pub const HEIGHT: usize = 480;

/// What a frame shows besides the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Style {
    pub width: usize,
    pub height: usize,
    /// The text band.
    pub overlay: bool,
    /// The perceived-pose ghost.
    pub ghost: bool,
}

impl Default for Style {
    fn default() -> Self {
        Self { width: WIDTH, height: HEIGHT, overlay: true, ghost: true }
    }
}

/// The renderer and the font, made once and used for every episode.
#[derive(Debug)]
pub struct Studio {
    renderer: sim::FrameRenderer,
    font: Typeface,
    style: Style,
    /// A pixel policy's own view, re-rendered beside the overhead one (made for the first
    /// pixel episode, again when an episode's frames differ in size).
    agent: Option<AgentView>,
    /// Of the agent's stacks re-rendered so far: how many had a logged hash, how many matched.
    agent_checked: (usize, usize),
}

/// What a pixel policy saw: its frames re-rendered through the episode's actual camera and
/// light at its own size and stacked as its environment stacked them, each stack checked
/// against the hash its evaluation logged.
#[derive(Debug)]
struct AgentView {
    config: task::pixels::PixelConfig,
    server: sim::FrameServer,
    stack: task::pixels::FrameStack,
    /// The (episode, state) the stack is at, and whether its hash is the log's (`None`:
    /// nothing logged).
    at: Option<((u64, usize), Option<bool>)>,
}

impl AgentView {
    fn new(config: task::pixels::PixelConfig, replay: &Replay<'_>) -> Result<Self> {
        let server = sim::FrameServer::new(replay.env().sim(), config.width, config.height)
            .context("rendering the agent's view")?;
        Ok(Self { config, server, stack: task::pixels::FrameStack::new(config), at: None })
    }

    /// Brings the stack to the replay's state: its first frame at reset, then one per action.
    fn follow(&mut self, replay: &Replay<'_>) -> Result<()> {
        let (episode, index) = (replay.episode().id, replay.index());
        if self.at.is_some_and(|(at, _)| at == (episode, index)) {
            return Ok(());
        }
        let env = replay.env();
        let frame = self.server.render(env.sim(), &env.view()).context("rendering the agent's view")?;
        let stacked = match self.at {
            _ if index == 0 => self.stack.start(frame),
            Some(((e, at), _)) if e == episode && at + 1 == index => self.stack.push(frame),
            _ => bail!("the agent's view must follow the episode from reset (asked for state {index})"),
        };
        let matches = replay.logged_pixels_hash().map(|h| h == audit::pixels_hash(stacked));
        self.at = Some(((episode, index), matches));
        Ok(())
    }

    /// The newest frame of the stack, each pixel a `scale × scale` square.
    fn newest(&self, scale: usize) -> Image {
        let (w, h) = (self.config.width, self.config.height);
        let frame = self.stack.newest().expect("drawn after follow() stacked a frame");
        let mut img = Image::filled(w * scale, h * scale, [0, 0, 0]);
        for y in 0..h * scale {
            for x in 0..w * scale {
                let from = ((y / scale) * w + x / scale) * 3;
                let to = (y * w * scale + x) * 3;
                img.rgb[to..to + 3].copy_from_slice(&frame[from..from + 3]);
            }
        }
        img
    }
}

impl Studio {
    /// A renderer for `scene` and the overlay font; an error says what is missing.
    pub fn open(scene: &Path, style: Style) -> Result<Self> {
        let font = Typeface::load()?;
        let sim = sim::Sim::load(scene).with_context(|| format!("loading scene {}", scene.display()))?;
        let renderer =
            sim::FrameRenderer::new(&sim, style.width, style.height).context("no offscreen GL context")?;
        Ok(Self { renderer, font, style, agent: None, agent_checked: (0, 0) })
    }

    /// Keeps a pixel policy's view in step with `replay`: called at every state of an episode,
    /// in order, whether or not that state is drawn. Does nothing for a state policy's log.
    pub fn follow(&mut self, replay: &Replay<'_>) -> Result<()> {
        let Some(config) = replay.episode().pixels else { return Ok(()) };
        if self.agent.as_ref().is_none_or(|a| a.config != config) {
            self.agent = None;
            self.agent = Some(AgentView::new(config, replay)?);
        }
        let agent = self.agent.as_mut().expect("made above");
        let before = agent.at;
        agent.follow(replay)?;
        if agent.at != before
            && let Some((_, Some(matched))) = agent.at
        {
            self.agent_checked.0 += 1;
            self.agent_checked.1 += usize::from(matched);
        }
        Ok(())
    }

    /// Of a pixel policy's stacks re-rendered so far, (compared with a logged hash, matched);
    /// `None` when none had one.
    pub fn agent_view_checked(&self) -> Option<(usize, usize)> {
        (self.agent_checked.0 > 0).then_some(self.agent_checked)
    }

    /// The current state of `replay` as a frame, with the ghost and the overlay its style asks.
    /// A pixel policy's log gets its own view as an inset instead of the ghost (it perceives no
    /// pose: its belief is the image), [`Studio::follow`] first.
    pub fn frame(&mut self, replay: &mut Replay<'_>) -> Result<Image> {
        self.follow(replay)?;
        let pixels = replay.episode().pixels.is_some();
        let ghost = (self.style.ghost && !pixels).then(|| perceived(replay.obs()));
        let (width, height) = self.renderer.size();
        let rgb = self.renderer.render_with(replay.sim_mut(), ghost)?.to_vec();
        let mut img = Image { width, height, rgb };
        let px = (width as f32 / 40.0).max(9.0);
        if let Some(agent) = self.agent.as_ref().filter(|_| pixels) {
            self.inset(&mut img, agent, px);
        }
        if self.style.overlay {
            self.font.caption_band(&mut img, px, &overlay_lines(replay), true);
            if self.style.ghost && !pixels {
                let legend = [vec![Span::new("blue box: the object pose the policy perceives", BLUE)]];
                self.font.caption_band(&mut img, px * 0.85, &legend, false);
            }
        }
        Ok(img)
    }

    /// The agent's newest frame, enlarged to about 40% of the frame's height, framed in white
    /// at the right edge, captioned with what it is and whether its stack is the log's.
    fn inset(&self, img: &mut Image, agent: &AgentView, px: f32) {
        let c = agent.config;
        let scale = (img.height * 2 / 5 / c.height).min(img.width * 2 / 5 / c.width).max(1);
        let view = agent.newest(scale);
        let mut framed = Image::filled(view.width + 4, view.height + 4, WHITE);
        framed.blit(&view, 2, 2);
        let x = img.width.saturating_sub(framed.width + 8);
        let y = img.height.saturating_sub(framed.height) / 2;
        img.blit(&framed, x, y);
        let small = px * 0.8;
        let lh = self.font.line_height(small);
        let (check, color) = match agent.at.and_then(|(_, m)| m) {
            Some(true) => ("frames match the log", GREEN),
            Some(false) => ("frames differ from the log", RED),
            None => ("no frame hash logged", GREY),
        };
        let lines = [
            vec![Span::new(format!("agent's view {}×{}, newest of {}", c.width, c.height, c.frames), WHITE)],
            vec![Span::new(check, color)],
        ];
        let top = (y + framed.height + 4).min(img.height.saturating_sub(2 * lh));
        img.darken(x, top, framed.width, 2 * lh, 0.3);
        for (i, line) in lines.iter().enumerate() {
            self.font.draw(img, x as f32 + 2.0, (top + i * lh) as f32, small, line);
        }
    }
}

/// The pose the robot perceives, from its observation.
pub fn perceived(obs: &[f32]) -> sim::Ghost {
    let (pos, yaw) = runs::export::perceived(obs);
    sim::Ghost { pos, yaw }
}

/// `+0.0123`: a signed value for the overlay.
fn num(x: f64) -> String {
    format!("{x:+.4}")
}

/// The overlay's lines for the replay's current state.
fn overlay_lines(replay: &Replay<'_>) -> Vec<Vec<Span>> {
    let ep = replay.episode();
    let contact = task::obs::field("contact").expect("push-v1 field");
    let touching = task::obs::values(replay.obs(), &contact)[0] > 0.5;
    let mut lines = vec![vec![
        Span::new(format!("{}  ", ep.condition.name), ORANGE),
        Span::new(
            format!("seed {}  episode {}  step {}/{}", ep.seed, ep.id, replay.index(), ep.steps()),
            WHITE,
        ),
    ]];
    let Some((rec, info)) = replay.last_step() else {
        lines.push(vec![Span::new("reset: no action yet", GREY)]);
        return lines;
    };
    let mut action = vec![Span::new(format!("action {}", rec.action_label_short()), WHITE)];
    match (&rec.critic_q, &rec.q_all, rec.online_q) {
        (Some(qs), _, _) => {
            let parts: Vec<String> =
                qs.iter().enumerate().map(|(i, q)| format!("Q{} {}", i + 1, num(*q))).collect();
            action.push(Span::new(format!("   {}", parts.join("  ")), CYAN));
        }
        (None, Some(all), q) => {
            let max = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let q = q.map(|q| format!("Q {}  ", num(q))).unwrap_or_default();
            action.push(Span::new(format!("   {q}maxQ {}", num(max)), CYAN));
        }
        (None, None, Some(q)) => action.push(Span::new(format!("   Q {}", num(q)), CYAN)),
        (None, None, None) => action.push(Span::new("   (no values)", GREY)),
    }
    lines.push(action);
    let td = match rec.td_error {
        Some(d) => Span::new(format!("   TD {}", num(d)), CYAN),
        None => Span::new("   TD -", GREY),
    };
    lines.push(vec![Span::new(format!("reward {}", num(rec.reward)), WHITE), td]);
    let e = &info.events;
    let tag =
        |on: bool, name: &str, color: [u8; 3]| Span::new(format!("{name}  "), if on { color } else { DIM });
    let mut events = vec![
        tag(touching, "contact", CYAN),
        tag(e.collision_onset, "collision", RED),
        tag(e.force_spike_onset, "force-spike", MAGENTA),
        tag(e.success, "success", GREEN),
    ];
    if e.object_lost {
        events.push(Span::new("object-lost  ", RED));
    }
    if e.unstable {
        events.push(Span::new("unstable  ", RED));
    }
    if let Some(end) = info.end {
        events.push(Span::new(format!("end: {}", end.name()), WHITE));
    }
    lines.push(events);
    lines
}

/// Short action labels for the overlay (`(0.25, -1.00)` for a vector).
trait ShortLabel {
    fn action_label_short(&self) -> String;
}

impl ShortLabel for audit::TransitionRecord {
    fn action_label_short(&self) -> String {
        match (&self.action_name, &self.action) {
            (None, Some(v)) => {
                let parts: Vec<String> = v.iter().map(|x| format!("{x:+.2}")).collect();
                format!("({})", parts.join(", "))
            }
            _ => self.action_label(),
        }
    }
}

/// An MP4 being written by `ffmpeg` from raw RGB frames.
struct Mp4 {
    child: Child,
    stdin: Option<ChildStdin>,
    path: PathBuf,
    frames: usize,
}

impl Mp4 {
    fn start(path: &Path, width: usize, height: usize) -> Result<Self> {
        let mut child = Command::new("ffmpeg")
            .args(["-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s"])
            .arg(format!("{width}x{height}"))
            .args(["-r", "25", "-i", "-", "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p"])
            .args(["-movflags", "+faststart"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting ffmpeg (apt-get install ffmpeg)")?;
        let stdin = child.stdin.take();
        Ok(Self { child, stdin, path: path.to_path_buf(), frames: 0 })
    }

    fn frame(&mut self, img: &Image) -> Result<()> {
        self.stdin
            .as_mut()
            .expect("open until finish")
            .write_all(&img.rgb)
            .context("writing a frame to ffmpeg")?;
        self.frames += 1;
        Ok(())
    }

    fn finish(mut self) -> Result<usize> {
        drop(self.stdin.take());
        let out = self.child.wait_with_output()?;
        if !out.status.success() {
            bail!(
                "ffmpeg failed on {}: {}",
                self.path.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        Ok(self.frames)
    }
}

/// Writes `img` as an 8-bit RGB PNG.
pub fn write_png(img: &Image, path: &Path) -> Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), img.width as u32, img.height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().with_context(|| format!("writing {}", path.display()))?;
    w.write_image_data(&img.rgb).with_context(|| format!("writing {}", path.display()))?;
    w.finish().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Which frame a still is: a state index, or the last state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Still {
    At(usize),
    Last,
}

impl std::str::FromStr for Still {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "last" => Ok(Self::Last),
            n => n.parse().map(Self::At).map_err(|_| format!("`{s}`: a state index (0 = reset) or `last`")),
        }
    }
}

/// The frames at `stills` of `episode` (after verifying the whole episode against its log).
pub fn stills(studio: &mut Studio, episode: &LoggedEpisode, stills: &[Still]) -> Result<Vec<Image>> {
    episode.verify()?;
    let steps = episode.steps();
    let mut wanted: Vec<usize> = stills
        .iter()
        .map(|s| match *s {
            Still::At(i) => i,
            Still::Last => steps,
        })
        .collect();
    if let Some(&bad) = wanted.iter().find(|&&i| i > steps) {
        bail!("episode {} has states 0..={steps}; no state {bad}", episode.id);
    }
    let mut replay = Replay::start(episode)?;
    let mut found: Vec<(usize, Image)> = Vec::new();
    loop {
        if wanted.contains(&replay.index()) {
            found.push((replay.index(), studio.frame(&mut replay)?));
        } else {
            studio.follow(&replay)?;
        }
        if !replay.advance()? {
            break;
        }
    }
    wanted.dedup();
    Ok(wanted
        .iter()
        .map(|i| found.iter().find(|(j, _)| j == i).expect("every state was visited").1.clone())
        .collect())
}

/// Films `episode` into `out` (MP4): one frame at reset and one per action. The episode is
/// verified against its log before anything is written; returns the number of frames.
pub fn film(studio: &mut Studio, episode: &LoggedEpisode, out: &Path) -> Result<usize> {
    episode.verify()?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let (w, h) = studio.renderer.size();
    let mut mp4 = Mp4::start(out, w, h)?;
    let result = (|| -> Result<()> {
        let mut replay = Replay::start(episode)?;
        loop {
            mp4.frame(&studio.frame(&mut replay)?)?;
            if !replay.advance()? {
                return Ok(());
            }
        }
    })();
    let frames = mp4.finish();
    if let Err(e) = result.and(frames.as_ref().map(|_| ()).map_err(|e| anyhow::anyhow!("{e:#}"))) {
        let _ = std::fs::remove_file(out);
        return Err(e);
    }
    frames
}

/// Films the first `k` seeds of each condition named in `conditions` (all when empty) of an
/// evaluation's audit log into `dir`; returns the files written. Says once and returns nothing
/// if rendering is unavailable.
pub fn record_panel(job: &runs::VideoJob<'_>) -> Result<Vec<PathBuf>> {
    let log = AuditLog::open(&ReplaySource {
        audit: job.audit.to_path_buf(),
        panel: Some(job.panel.path.clone()),
        scene: Some(job.scene.to_path_buf()),
    })?;
    let mut studio =
        match Studio::open(job.scene, Style::default()).and_then(|s| ffmpeg_present().map(|()| s)) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("note: no evaluation videos: {e:#}");
                return Ok(Vec::new());
            }
        };
    std::fs::create_dir_all(&job.dir).with_context(|| format!("creating {}", job.dir.display()))?;
    let episodes = log.episodes();
    let mut written = Vec::new();
    for cond in
        job.panel.conditions.iter().filter(|c| job.conditions.is_empty() || job.conditions.contains(&c.name))
    {
        for &seed in job.panel.seeds.iter().take(job.per_condition) {
            let Some(summary) = episodes.iter().find(|e| e.condition == cond.name && e.seed == seed) else {
                bail!("{} has no episode of seed {seed} under {}", job.audit.display(), cond.name);
            };
            let path = job.dir.join(format!("{}-seed{seed}.mp4", cond.name));
            film(&mut studio, &log.episode(summary.id)?, &path)?;
            written.push(path);
        }
    }
    Ok(written)
}

/// `Ok` when `ffmpeg` runs.
fn ffmpeg_present() -> Result<()> {
    Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .context("starting ffmpeg (apt-get install ffmpeg)")?;
    Ok(())
}

/// `pushbench video AUDIT.mcap --episode ID`: re-render one logged episode.
#[derive(Args, Debug)]
pub struct VideoArgs {
    /// The evaluation's audit log (audit.mcap from `pushbench eval`).
    pub audit: PathBuf,
    /// The episode id (as `pushbench audit` lists them).
    #[arg(long)]
    pub episode: u64,
    /// Output: an .mp4 (the episode) or a .png (one frame, see --frame). Default:
    /// videos/episode-ID.mp4 beside the log.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// For a .png: the state to draw (0 = reset, k = after the k-th action, `last`).
    #[arg(long, default_value = "0")]
    pub frame: Still,
    /// The panel the log was made with (default: the log's `panel_path`; its hash must match).
    #[arg(long)]
    pub panel: Option<PathBuf>,
    /// The scene (default: the log's `scene`; its sha256 must match).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Leave out the text band.
    #[arg(long)]
    pub no_overlay: bool,
    /// Leave out the perceived-pose ghost.
    #[arg(long)]
    pub no_ghost: bool,
}

pub fn run(args: &VideoArgs) -> Result<()> {
    let log = AuditLog::open(&ReplaySource {
        audit: args.audit.clone(),
        panel: args.panel.clone(),
        scene: args.scene.clone(),
    })?;
    let episode = log.episode(args.episode)?;
    let out = args.out.clone().unwrap_or_else(|| {
        args.audit
            .parent()
            .unwrap_or(Path::new("."))
            .join("videos")
            .join(format!("episode-{}.mp4", args.episode))
    });
    let style = Style { overlay: !args.no_overlay, ghost: !args.no_ghost, ..Style::default() };
    let mut studio = Studio::open(log.scene(), style)?;
    if out.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        let img = stills(&mut studio, &episode, &[args.frame])?.remove(0);
        write_png(&img, &out)?;
        println!(
            "written: {} ({}x{}, episode {} state {:?})",
            out.display(),
            img.width,
            img.height,
            episode.id,
            args.frame
        );
    } else {
        let frames = film(&mut studio, &episode, &out)?;
        println!(
            "written: {} ({frames} frames, episode {} of {})",
            out.display(),
            episode.id,
            args.audit.display()
        );
    }
    if let Some((compared, matched)) = studio.agent_view_checked() {
        println!(
            "agent's view: {matched} of {compared} re-rendered frame stacks match the log's pixels_hash{}",
            if matched == compared {
                ""
            } else {
                " (frames depend on the GL renderer: compare the log's provenance)"
            }
        );
    }
    Ok(())
}
