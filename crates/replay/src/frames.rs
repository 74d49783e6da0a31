//! Replay storage for image observations: each frame stored once, as bytes, and stacked when
//! sampled.
//!
//! Why: a stacked observation of `k` frames shares `k − 1` of them with the one before it, and
//! a pixel is a byte, so storing every stacked row as `f32` would cost `4k` times the memory.
//! Here frame `f` is the newest frame of the observation at which the `f`-th stored action was
//! taken; its stack is read back by walking from `f` towards older frames of the same episode
//! (an episode's first frame fills the older slots, as [`gym::ImageShape`]'s stacking does at
//! reset). The ring keeps `capacity + k − 1` frames, so the oldest stored transition still
//! finds its older frames. A transition's next observation is its own stack shifted by one
//! with the next frame last: the episode's final frame (kept per ending transition, as the
//! replay keeps final vectors), the tail frame of the newest transition, or the next
//! transition's frame.
//!
//! Every push checks that the stacks it would give back equal the observations it was given,
//! bit for bit, so what a minibatch holds is exactly what the environment returned.

use crate::error::ReplayError;
use gym::ImageShape;

/// The frame ring of a [`crate::ReplayBuffer`] (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameStore {
    shape: ImageShape,
    /// Frames the ring holds: the buffer's capacity plus `frames − 1`.
    ring_len: usize,
    /// Frame `f` at slot `f % ring_len`, `frame_len` bytes each.
    ring: Vec<u8>,
    /// Whether frame `f` is its episode's first.
    starts: Vec<bool>,
    /// Frames pushed (the number of the next frame).
    count: u64,
    /// Final frames of episode-ending transitions, by the buffer's final slot.
    finals: Vec<u8>,
    /// The newest transition's next frame when it did not end its episode.
    tail: Vec<u8>,
}

/// A frame store's contents, oldest first (trainer-state files).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameSnapshot {
    /// Frames from the oldest one a stored transition's stack reads, `frame_len` bytes each.
    pub frames: Vec<u8>,
    /// 1 where that frame is its episode's first.
    pub starts: Vec<u8>,
    /// Final frames of the episode-ending transitions, in chronological order.
    pub finals: Vec<u8>,
    /// The tail frame.
    pub tail: Vec<u8>,
}

/// Where one slot of a stack comes from.
#[derive(Clone, Copy)]
enum Source {
    Ring(u64),
    Final(usize),
    Tail,
}

impl FrameStore {
    /// An empty store for a buffer of `capacity` transitions.
    pub fn new(shape: ImageShape, capacity: usize) -> Self {
        let ring_len = capacity + shape.frames.saturating_sub(1);
        Self {
            shape,
            ring_len,
            ring: vec![0; ring_len * shape.frame_len()],
            starts: vec![false; ring_len],
            count: 0,
            finals: Vec::new(),
            tail: vec![0; shape.frame_len()],
        }
    }

    /// Bytes [`FrameStore::new`] allocates for `capacity` transitions (final frames come on
    /// top as episodes end, one per ending transition stored).
    pub fn bytes_needed(shape: ImageShape, capacity: usize) -> Option<u64> {
        let frames = (capacity as u64).checked_add(shape.frames.saturating_sub(1) as u64)?;
        frames.checked_mul(shape.frame_len() as u64 + 1)
    }

    /// The image shape.
    pub fn shape(&self) -> ImageShape {
        self.shape
    }

    /// Frames pushed.
    pub fn count(&self) -> u64 {
        self.count
    }

    fn frame(&self, source: Source) -> &[u8] {
        let n = self.shape.frame_len();
        match source {
            Source::Ring(f) => &self.ring[(f % self.ring_len as u64) as usize * n..][..n],
            Source::Final(slot) => &self.finals[slot * n..][..n],
            Source::Tail => &self.tail,
        }
    }

    fn is_start(&self, f: u64) -> bool {
        self.starts[(f % self.ring_len as u64) as usize]
    }

    /// The sources of frame `f`'s stack, oldest first.
    fn stack_of(&self, f: u64) -> impl Iterator<Item = Source> + '_ {
        let k = self.shape.frames;
        let mut slots = vec![Source::Ring(f); k];
        let mut cur = f;
        for slot in slots[..k - 1].iter_mut().rev() {
            if !self.is_start(cur) {
                cur -= 1;
            }
            *slot = Source::Ring(cur);
        }
        slots.into_iter()
    }

    /// The sources of the stack after frame `f`'s with `next` as the newest frame.
    fn next_stack_of(&self, f: u64, next: Source) -> impl Iterator<Item = Source> + '_ {
        let k = self.shape.frames;
        let mut slots = vec![next; k];
        let mut cur = f;
        for slot in slots[..k - 1].iter_mut().rev() {
            *slot = Source::Ring(cur);
            if !self.is_start(cur) {
                cur -= 1;
            }
        }
        slots.into_iter()
    }

    /// Writes the stacked image of `sources` (oldest first) into `out`, channels-last, each
    /// byte as an `f32`.
    fn write_stack(&self, sources: impl Iterator<Item = Source>, out: &mut [f32]) {
        assert_eq!(out.len(), self.shape.stacked_len(), "stacked image length");
        self.for_each_value(sources, |i, b| out[i] = f32::from(b));
    }

    /// Whether `image` is the stacked image of `sources`, bit for bit (no copy made).
    fn stack_equals(&self, sources: impl Iterator<Item = Source>, image: &[f32]) -> bool {
        let mut same = image.len() == self.shape.stacked_len();
        if same {
            self.for_each_value(sources, |i, b| same &= f32::from(b).to_bits() == image[i].to_bits());
        }
        same
    }

    /// Calls `visit(index in the stacked image, byte)` for every value of the stack of
    /// `sources` (oldest first), channels-last: the one place the stacking order is written.
    /// Pixel by pixel, so the stacked image is visited in memory order.
    fn for_each_value(&self, sources: impl Iterator<Item = Source>, mut visit: impl FnMut(usize, u8)) {
        let frames: Vec<&[u8]> = sources.map(|source| self.frame(source)).collect();
        let mut i = 0;
        for p in 0..self.shape.height * self.shape.width {
            for frame in &frames {
                for &b in &frame[3 * p..3 * p + 3] {
                    visit(i, b);
                    i += 1;
                }
            }
        }
    }

    /// Frame `f`'s stack into `out` (the observation at which its action was taken).
    pub(crate) fn write_obs(&self, f: u64, out: &mut [f32]) {
        self.write_stack(self.stack_of(f), out);
    }

    /// The next observation's stack of frame `f`'s transition into `out`: `final_slot` its
    /// final frame, else the tail frame when `newest`, else frame `f + 1`.
    pub(crate) fn write_next_obs(&self, f: u64, final_slot: Option<usize>, newest: bool, out: &mut [f32]) {
        let next = match (final_slot, newest) {
            (Some(slot), _) => Source::Final(slot),
            (None, true) => Source::Tail,
            (None, false) => Source::Ring(f + 1),
        };
        self.write_stack(self.next_stack_of(f, next), out);
    }

    /// The newest frame of a stacked image (its last 3 channels), refused unless every value is
    /// a byte.
    fn newest_frame(&self, image: &[f32], what: &'static str) -> Result<Vec<u8>, ReplayError> {
        let depth = self.shape.channels();
        let mut frame = Vec::with_capacity(self.shape.frame_len());
        for (p, px) in image.chunks_exact(depth).enumerate() {
            for (c, &v) in px[depth - 3..].iter().enumerate() {
                let byte = v as u8;
                if f32::from(byte) != v {
                    return Err(ReplayError::Pixels(format!(
                        "{what}: pixel {p} channel {c} is {v}, not an integer in 0..=255"
                    )));
                }
                frame.push(byte);
            }
        }
        Ok(frame)
    }

    /// Stores the frames of one transition's `obs` and `next_obs` images (see the module docs):
    /// `continues` unless `obs` is its episode's first, `final_slot` the buffer's slot for an
    /// episode-ending transition's final frame. Refused, storing nothing, when a value is not a
    /// byte, when a continuing `obs` is not the last next observation, or when the images are
    /// not the stacks this store gives back.
    pub(crate) fn push(
        &mut self,
        obs: &[f32],
        next_obs: &[f32],
        continues: bool,
        final_slot: Option<usize>,
    ) -> Result<(), ReplayError> {
        let frame = self.newest_frame(obs, "replay obs")?;
        let next = self.newest_frame(next_obs, "replay next_obs")?;
        if continues && frame != self.tail {
            return Err(ReplayError::ReplayDiscontinuity);
        }
        let start = !continues;
        let n = self.shape.frame_len();
        let (f, at) = (self.count, (self.count % self.ring_len as u64) as usize);
        let (old_frame, old_start) = (self.ring[at * n..][..n].to_vec(), self.starts[at]);
        self.ring[at * n..][..n].copy_from_slice(&frame);
        self.starts[at] = start;
        let old_tail = std::mem::replace(&mut self.tail, next.clone());
        let obs_ok = self.stack_equals(self.stack_of(f), obs);
        if !(obs_ok && self.stack_equals(self.next_stack_of(f, Source::Tail), next_obs)) {
            self.ring[at * n..][..n].copy_from_slice(&old_frame);
            self.starts[at] = old_start;
            self.tail = old_tail;
            let which = if obs_ok { "next_obs" } else { "obs" };
            return Err(ReplayError::Pixels(format!(
                "replay {which}: the stacked frames are not the previous frames with the newest one \
                 last (oldest first, an episode's first frame in every slot at reset)"
            )));
        }
        if let Some(slot) = final_slot {
            if self.finals.len() < (slot + 1) * n {
                self.finals.resize((slot + 1) * n, 0);
            }
            self.finals[slot * n..][..n].copy_from_slice(&next);
        }
        self.count += 1;
        Ok(())
    }

    /// The contents for `len` stored transitions whose episode-ending ones have their final
    /// frames in `final_slots` (chronological order).
    pub(crate) fn snapshot(&self, len: usize, final_slots: impl Iterator<Item = usize>) -> FrameSnapshot {
        let first_needed = self.count - len as u64;
        let back = first_needed.min(self.shape.frames.saturating_sub(1) as u64);
        let mut s = FrameSnapshot { tail: self.tail.clone(), ..FrameSnapshot::default() };
        for f in first_needed - back..self.count {
            s.frames.extend_from_slice(self.frame(Source::Ring(f)));
            s.starts.push(u8::from(self.is_start(f)));
        }
        for slot in final_slots {
            s.finals.extend_from_slice(self.frame(Source::Final(slot)));
        }
        s
    }

    /// A store of `capacity` transitions holding `snap`, whose `ends` ending transitions take
    /// final slots `0..ends` in order; refused when a length disagrees.
    pub(crate) fn from_snapshot(
        shape: ImageShape,
        capacity: usize,
        len: usize,
        ends: usize,
        snap: &FrameSnapshot,
    ) -> Result<Self, ReplayError> {
        let n = shape.frame_len();
        let frames = snap.starts.len();
        let back = frames.checked_sub(len).filter(|b| *b < shape.frames);
        let check = |what: &str, expected: usize, got: usize| {
            if expected == got { Ok(()) } else { Err(ReplayError::shape(what, expected, got)) }
        };
        let Some(_) = back else {
            return Err(ReplayError::Metadata(format!(
                "replay/frames: {frames} frames for {len} transitions of {}-frame stacks",
                shape.frames
            )));
        };
        check("replay/frames", frames * n, snap.frames.len())?;
        check("replay/final_frames", ends * n, snap.finals.len())?;
        check("replay/tail_frame", n, snap.tail.len())?;
        let mut store = Self::new(shape, capacity);
        for (f, (frame, &start)) in snap.frames.chunks_exact(n).zip(&snap.starts).enumerate() {
            let at = f % store.ring_len;
            store.ring[at * n..][..n].copy_from_slice(frame);
            store.starts[at] = start != 0;
        }
        store.count = frames as u64;
        store.finals = snap.finals.clone();
        store.tail = snap.tail.clone();
        Ok(store)
    }
}
