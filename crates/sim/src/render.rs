//! Offscreen frames of the `overhead` camera (feature `render`), for evaluation videos and
//! pixel observations.
//!
//! mujoco-rs renders through an EGL pbuffer context; with Mesa's software EGL this works on
//! machines without a display or GPU. Where no context can be made, [`FrameRenderer::new`]
//! returns an error (it never aborts), and callers go on without video.
//!
//! Why the renderer keeps a copy of the model: what the image sees of a condition (the actual
//! camera pose, the light) is visual only, so it is written into the renderer's own model and
//! data, never into the physics. Each frame copies the physics state's positions (qpos and the
//! mocap poses) into that copy and recomputes its kinematics there, so a [`View`] changes the
//! picture and leaves every physics byte, and so every state observation, as it was.
//!
//! A frame can carry a [`Ghost`]: a translucent box of the object's size at a pose the caller
//! gives (the pose the robot perceives), added as a decoration geom to the scene MuJoCo draws
//! (`mjv_initGeom` into the renderer's user scene, merged after `mjv_updateScene`). It is drawn
//! a little larger than the object, so where belief and truth coincide it wraps the block
//! instead of fighting it for the same depth.

use mujoco_rs::prelude::{MjData, MjModel, MjtGeom, MjvCamera};
use mujoco_rs::renderer::MjRenderer;

use std::sync::mpsc;

use crate::{Sim, SimError, View};

/// How much larger than the object the ghost is drawn, per half-size, m.
pub const GHOST_MARGIN: f64 = 0.002;
/// The ghost's colour (RGBA; translucent).
pub const GHOST_RGBA: [f32; 4] = [0.15, 0.55, 1.0, 0.4];

/// A perceived object pose to draw as a translucent box: position (world, m) and yaw about
/// world z (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ghost {
    /// Centre, world frame, m.
    pub pos: [f64; 3],
    /// Yaw about world z, rad.
    pub yaw: f64,
}

/// The model's own camera and light values, restored before a [`View`] is applied.
#[derive(Debug, Clone)]
struct NominalLook {
    cam_pos: [f64; 3],
    cam_quat: [f64; 4],
    light_diffuse: Vec<[f32; 3]>,
    light_ambient: Vec<[f32; 3]>,
    light_dir: Vec<[f64; 3]>,
    headlight_diffuse: [f32; 3],
    headlight_ambient: [f32; 3],
}

/// Renders RGB frames (row-major, top row first, 3 bytes a pixel) of the `overhead` camera.
#[derive(Debug)]
pub struct FrameRenderer {
    renderer: MjRenderer,
    /// The renderer's own copy of the model and data (see the module docs).
    visual: MjData<Box<MjModel>>,
    camera: usize,
    nominal: NominalLook,
    width: usize,
    height: usize,
    object_half: [f64; 3],
}

impl FrameRenderer {
    /// A renderer for `sim`'s model at `width × height` (at most the model's offscreen buffer,
    /// 640 × 480 for the shipped scene).
    pub fn new(sim: &Sim, width: usize, height: usize) -> Result<Self, SimError> {
        let model = sim.data.model();
        let (max_width, max_height) = Self::max_size(sim);
        if width == 0 || height == 0 || width > max_width || height > max_height {
            let scene = sim.path().display().to_string();
            return Err(SimError::FrameSize { width, height, max_width, max_height, scene });
        }
        let camera = sim.ids.overhead_camera;
        if model.cam_bodyid()[camera] != 0 {
            return Err(SimError::Render("the overhead camera must be a child of the world body".into()));
        }
        let nominal = NominalLook {
            cam_pos: model.cam_pos()[camera],
            cam_quat: model.cam_quat()[camera],
            light_diffuse: model.light_diffuse().to_vec(),
            light_ambient: model.light_ambient().to_vec(),
            light_dir: model.light_dir().to_vec(),
            headlight_diffuse: model.vis().headlight.diffuse,
            headlight_ambient: model.vis().headlight.ambient,
        };
        let visual = MjData::new(Box::new(model.clone()));
        let renderer = MjRenderer::builder()
            .width(width as u32)
            .height(height as u32)
            .camera(MjvCamera::new_fixed(sim.ids.overhead_camera))
            .rgb(true)
            .depth(false)
            .num_visual_user_geom(1)
            .build(model)
            .map_err(|e| SimError::Render(e.to_string()))?;
        let object_half = model.geom_size()[sim.ids.object_geom];
        Ok(Self { renderer, visual, camera, nominal, width, height, object_half })
    }

    /// Frames from now on see `view` (the actual camera, the light); an invalid view is an
    /// error and changes nothing.
    pub fn set_view(&mut self, view: &View) -> Result<(), SimError> {
        view.validate()?;
        let n = &self.nominal;
        // SAFETY: only float parameters of the renderer's own copy are written (a camera pose,
        // light colours and directions); no index, size or address field changes, which is
        // what `model_mut` is unsafe about.
        let model = unsafe { self.visual.model_mut() };
        model.cam_pos_mut()[self.camera] = view.camera_pos.unwrap_or(n.cam_pos);
        model.cam_quat_mut()[self.camera] = view.camera_quat.map_or(n.cam_quat, crate::view::normalised);
        for (i, light) in model.light_diffuse_mut().iter_mut().enumerate() {
            *light = n.light_diffuse[i].map(|c| c * view.light_diffuse_scale as f32);
        }
        for (i, light) in model.light_ambient_mut().iter_mut().enumerate() {
            *light = n.light_ambient[i].map(|c| c * view.light_ambient_scale as f32);
        }
        for (i, dir) in model.light_dir_mut().iter_mut().enumerate() {
            *dir = view.light_dir.map_or(n.light_dir[i], crate::view::normalised);
        }
        let headlight = &mut self.visual.model_vis_mut().headlight;
        headlight.diffuse = n.headlight_diffuse.map(|c| c * view.light_diffuse_scale as f32);
        headlight.ambient = n.headlight_ambient.map(|c| c * view.light_ambient_scale as f32);
        Ok(())
    }

    /// Who draws the frames: the GL context's vendor, renderer and version strings
    /// (`Mesa / llvmpipe (LLVM …) / 4.5 …`), part of an image result's identity (another renderer
    /// may round differently). Draws one frame first, so the context is current. `None` when
    /// the GL library or its strings cannot be read.
    pub fn gl_identity(&mut self) -> Option<String> {
        self.renderer.sync_data(&mut self.visual).ok()?;
        self.renderer.render().ok()?;
        gl_strings()
    }

    /// The largest frame `sim`'s scene can render: its offscreen buffer (width, height).
    pub fn max_size(sim: &Sim) -> (usize, usize) {
        let global = &sim.data.model().vis().global;
        (global.offwidth.max(0) as usize, global.offheight.max(0) as usize)
    }

    /// Frame size (width, height).
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Renders the current state of `sim`; returns its RGB bytes.
    pub fn render(&mut self, sim: &mut Sim) -> Result<&[u8], SimError> {
        self.render_with(sim, None)
    }

    /// Renders the current state of `sim` with `ghost` drawn in the scene (none: the plain
    /// frame); returns its RGB bytes.
    pub fn render_with(&mut self, sim: &mut Sim, ghost: Option<Ghost>) -> Result<&[u8], SimError> {
        // The physics state's positions into the visual copy, then its kinematics there.
        let physics = sim.data_mut();
        self.visual.qpos_mut().copy_from_slice(physics.qpos());
        self.visual.mocap_pos_mut().copy_from_slice(physics.mocap_pos());
        self.visual.mocap_quat_mut().copy_from_slice(physics.mocap_quat());
        self.visual.forward_kinematics();
        self.renderer.sync_data(&mut self.visual).map_err(|e| SimError::Render(e.to_string()))?;
        let scene = self.renderer.user_scene_mut();
        scene.clear_geom();
        if let Some(g) = ghost {
            let (s, c) = g.yaw.sin_cos();
            // Row-major rotation about z, as MuJoCo stores geom frames.
            let mat = [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0];
            let size = self.object_half.map(|h| h + GHOST_MARGIN);
            // SAFETY: mjv_initGeom leaves matid and texid at -1 (no material, no texture) and a
            // box is neither a flex nor a skin, so the geom indexes nothing in the context.
            unsafe {
                scene.try_create_geom(
                    MjtGeom::mjGEOM_BOX,
                    Some(size),
                    Some(g.pos),
                    Some(mat),
                    Some(GHOST_RGBA),
                )
            }
            .map_err(|e| SimError::Render(e.to_string()))?;
        }
        self.renderer.render().map_err(|e| SimError::Render(e.to_string()))?;
        self.renderer.rgb_flat().ok_or_else(|| SimError::Render("the renderer produced no RGB frame".into()))
    }
}

/// `glGetString` of the current context's vendor, renderer and version, joined by " / ".
fn gl_strings() -> Option<String> {
    type GetString = unsafe extern "C" fn(u32) -> *const std::ffi::c_char;
    const NAMES: [u32; 3] = [0x1F00, 0x1F01, 0x1F02]; // GL_VENDOR, GL_RENDERER, GL_VERSION
    let get = ["libOpenGL.so.0", "libGL.so.1"].into_iter().find_map(|lib| {
        let lib = std::ffi::CString::new(lib).ok()?;
        // SAFETY: dlopen and dlsym with NUL-terminated names; a null result is checked. The
        // library stays loaded (no dlclose): GL was loaded by the renderer already.
        let symbol = unsafe {
            let handle = libc::dlopen(lib.as_ptr(), libc::RTLD_NOW | libc::RTLD_NOLOAD);
            let handle = if handle.is_null() { libc::dlopen(lib.as_ptr(), libc::RTLD_NOW) } else { handle };
            if handle.is_null() {
                return None;
            }
            libc::dlsym(handle, c"glGetString".as_ptr())
        };
        // SAFETY: `glGetString` has this signature in every GL.
        (!symbol.is_null())
            .then(|| unsafe { std::mem::transmute::<*mut std::ffi::c_void, GetString>(symbol) })
    })?;
    let strings: Option<Vec<String>> = NAMES
        .iter()
        .map(|&name| {
            // SAFETY: called with the renderer's context current (after a frame); a null
            // result (no context) is checked; the string is NUL-terminated and owned by GL.
            let text = unsafe { get(name) };
            (!text.is_null())
                .then(|| unsafe { std::ffi::CStr::from_ptr(text) }.to_string_lossy().into_owned())
        })
        .collect();
    Some(strings?.join(" / "))
}

/// A [`FrameRenderer`] on a thread of its own: what an environment holds that renders and must
/// move between threads (the pipelined collector steps it on another core), since a GL context
/// stays on the thread that made it current. Each frame sends the state's positions and the
/// view there and waits for the bytes, so frames are the renderer's, byte for byte.
#[derive(Debug)]
pub struct FrameServer {
    requests: Option<mpsc::Sender<Request>>,
    replies: mpsc::Receiver<Reply>,
    thread: Option<std::thread::JoinHandle<()>>,
    frame: Vec<u8>,
    size: (usize, usize),
}

#[derive(Debug)]
enum Request {
    Frame { view: View, qpos: Vec<f64>, mocap_pos: Vec<[f64; 3]>, mocap_quat: Vec<[f64; 4]> },
    Identity,
}

#[derive(Debug)]
enum Reply {
    Frame(Result<Vec<u8>, SimError>),
    Identity(Option<String>),
}

impl FrameServer {
    /// A renderer of `width × height` frames of `sim`'s scene (loaded again on its thread from
    /// the same file), refused as [`FrameRenderer::new`] refuses, before this returns.
    pub fn new(sim: &Sim, width: usize, height: usize) -> Result<Self, SimError> {
        let path = sim.path().to_path_buf();
        let (requests, incoming) = mpsc::channel::<Request>();
        let (outgoing, replies) = mpsc::channel::<Reply>();
        let (ready, made) = mpsc::channel::<Result<(), SimError>>();
        let thread = std::thread::Builder::new()
            .name("frame-server".into())
            .spawn(move || {
                let built = Sim::load(&path)
                    .and_then(|shadow| Ok((FrameRenderer::new(&shadow, width, height)?, shadow)));
                let (mut renderer, mut shadow) = match built {
                    Ok(pair) => {
                        let _ = ready.send(Ok(()));
                        pair
                    }
                    Err(e) => {
                        let _ = ready.send(Err(e));
                        return;
                    }
                };
                for request in incoming {
                    let reply = match request {
                        Request::Identity => Reply::Identity(renderer.gl_identity()),
                        Request::Frame { view, qpos, mocap_pos, mocap_quat } => {
                            let data = shadow.data_mut();
                            data.qpos_mut().copy_from_slice(&qpos);
                            data.mocap_pos_mut().copy_from_slice(&mocap_pos);
                            data.mocap_quat_mut().copy_from_slice(&mocap_quat);
                            let frame = renderer.set_view(&view).and_then(|()| renderer.render(&mut shadow));
                            Reply::Frame(frame.map(<[u8]>::to_vec))
                        }
                    };
                    if outgoing.send(reply).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| SimError::Render(format!("starting the frame-server thread: {e}")))?;
        let gone = || SimError::Render("the frame-server thread stopped before it was ready".into());
        made.recv().map_err(|_| gone())??;
        Ok(Self {
            requests: Some(requests),
            replies,
            thread: Some(thread),
            frame: Vec::new(),
            size: (width, height),
        })
    }

    /// Frame size (width, height).
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    fn ask(&self, request: Request) -> Result<Reply, SimError> {
        let gone = || SimError::Render("the frame-server thread has stopped".into());
        self.requests.as_ref().ok_or_else(gone)?.send(request).map_err(|_| gone())?;
        self.replies.recv().map_err(|_| gone())
    }

    /// The current state of `sim` as `view` sees it: RGB bytes, row-major, top row first
    /// ([`FrameRenderer::render`] after [`FrameRenderer::set_view`]).
    pub fn render(&mut self, sim: &Sim, view: &View) -> Result<&[u8], SimError> {
        let data = &sim.data;
        let request = Request::Frame {
            view: *view,
            qpos: data.qpos().to_vec(),
            mocap_pos: data.mocap_pos().to_vec(),
            mocap_quat: data.mocap_quat().to_vec(),
        };
        match self.ask(request)? {
            Reply::Frame(frame) => {
                self.frame = frame?;
                Ok(&self.frame)
            }
            Reply::Identity(_) => Err(SimError::Render("the frame server answered out of turn".into())),
        }
    }

    /// [`FrameRenderer::gl_identity`] of the server's renderer.
    pub fn gl_identity(&mut self) -> Option<String> {
        match self.ask(Request::Identity).ok()? {
            Reply::Identity(identity) => identity,
            Reply::Frame(_) => None,
        }
    }
}

impl Drop for FrameServer {
    fn drop(&mut self) {
        self.requests.take(); // the thread's loop ends with the channel
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
