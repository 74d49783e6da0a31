//! The frame store behind a replay buffer of image observations: every sampled observation,
//! stacked again from frames stored once, equals what the environment returned.

use gym::{ImageShape, ObsLayout};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use replay::{Minibatch, ReplayBuffer, ReplayError};
use std::collections::VecDeque;

const SHAPE: ImageShape = ImageShape { height: 2, width: 3, frames: 3 };
const LAYOUT: ObsLayout = ObsLayout { vector: 2, image: Some(SHAPE) };

/// (obs, action, reward, next_obs, terminated, truncated), as an environment with a
/// reference frame stacker returns them.
type Recorded = (Vec<f32>, usize, f64, Vec<f32>, bool, bool);

/// Stacks like the environment: oldest first, the first frame in every slot at reset.
fn stacked(recent: &VecDeque<Vec<u8>>, vector: [f32; 2]) -> Vec<f32> {
    let mut row = vector.to_vec();
    for p in 0..SHAPE.height * SHAPE.width {
        for frame in recent {
            row.extend(frame[3 * p..3 * p + 3].iter().map(|&b| f32::from(b)));
        }
    }
    row
}

/// Episodes of 1 to 5 steps (ending by termination or truncation in turn), each frame's
/// bytes drawn from a counter so every stacked observation is distinct.
fn episodes(n: usize) -> Vec<Recorded> {
    let mut out = Vec::new();
    let mut counter = 0u32;
    let mut frame = || {
        counter += 1;
        (0..SHAPE.frame_len()).map(|j| ((counter * 7 + j as u32 * 13) % 256) as u8).collect::<Vec<u8>>()
    };
    let mut e = 0usize;
    while out.len() < n {
        let len = 1 + (e * 3) % 5;
        let first = frame();
        let mut recent: VecDeque<Vec<u8>> = std::iter::repeat_n(first, SHAPE.frames).collect();
        let mut obs = stacked(&recent, [e as f32, 0.0]);
        for t in 0..len {
            recent.pop_front();
            recent.push_back(frame());
            let next = stacked(&recent, [e as f32, t as f32 + 1.0]);
            let end = t + 1 == len;
            out.push((
                obs,
                (e + t) % 4,
                t as f64,
                next.clone(),
                end && e.is_multiple_of(2),
                end && !e.is_multiple_of(2),
            ));
            obs = next;
        }
        e += 1;
    }
    out.truncate(n);
    out
}

fn push(buf: &mut ReplayBuffer, t: &Recorded) -> Result<(), ReplayError> {
    buf.push(&t.0, t.1, t.2, &t.3, t.4, t.5)
}

#[test]
fn every_stored_observation_is_what_the_env_returned_across_episodes_and_wraparound() {
    let ts = episodes(70);
    let capacity = 11;
    let mut buf = ReplayBuffer::with_layout(capacity, LAYOUT);
    let mut batch = Minibatch::new(16, LAYOUT.len());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (k, t) in ts.iter().enumerate() {
        push(&mut buf, t).unwrap();
        let first = (k + 1).saturating_sub(capacity);
        for (j, rec) in ts[first..=k].iter().enumerate() {
            let i = (first + j) % capacity;
            assert_eq!(buf.obs_of(i), rec.0, "obs of transition {} after {} pushes", first + j, k + 1);
            assert_eq!(
                buf.next_obs_of(i),
                rec.3,
                "next obs of transition {} after {} pushes",
                first + j,
                k + 1
            );
        }
        buf.sample_into(&mut rng, 3, 0.9, &mut batch);
        let d = LAYOUT.len();
        for r in 0..batch.len() {
            let obs = &batch.obs[r * d..(r + 1) * d];
            assert!(ts[first..=k].iter().any(|t| t.0 == obs), "a sampled row is a stored observation");
            let next = &batch.next_obs[r * d..(r + 1) * d];
            assert!(ts[first..=k].iter().any(|t| t.3 == next), "a sampled next row is an env observation");
        }
    }
}

#[test]
fn frames_cost_a_byte_each_once() {
    let capacity = 100_000;
    let image = ReplayBuffer::bytes_needed_for(capacity, LAYOUT).unwrap();
    let as_f32 = ReplayBuffer::bytes_needed(capacity, LAYOUT.len()).unwrap();
    let per_transition_frames = image - ReplayBuffer::bytes_needed(capacity, LAYOUT.vector).unwrap();
    // One frame and its start flag per transition, plus the ring's k − 1 extra frames.
    assert_eq!(per_transition_frames, (capacity as u64 + 2) * (SHAPE.frame_len() as u64 + 1));
    assert!(as_f32 > 2 * image, "{as_f32} vs {image}");
}

#[test]
fn snapshot_round_trip_preserves_observations_and_sampling() {
    let ts = episodes(60);
    let k = 31;
    let mut buf = ReplayBuffer::with_layout(12, LAYOUT);
    for t in &ts[..k] {
        push(&mut buf, t).unwrap();
    }
    let snap = buf.snapshot();
    let mut restored = ReplayBuffer::from_snapshot_with(12, LAYOUT, buf.head(), &snap).unwrap();
    assert_eq!(restored.snapshot(), snap);
    for t in &ts[k..] {
        push(&mut buf, t).unwrap();
        push(&mut restored, t).unwrap();
    }
    let (mut a, mut b) = (Minibatch::new(32, LAYOUT.len()), Minibatch::new(32, LAYOUT.len()));
    buf.sample_into(&mut ChaCha8Rng::seed_from_u64(9), 3, 0.9, &mut a);
    restored.sample_into(&mut ChaCha8Rng::seed_from_u64(9), 3, 0.9, &mut b);
    assert_eq!(a, b);
    assert_eq!(buf.snapshot(), restored.snapshot());
    let err = ReplayBuffer::from_snapshot(12, LAYOUT.len(), buf.head(), &snap).unwrap_err();
    assert!(err.to_string().contains("replay/obs"), "a state read as flat rows: {err}");
    let mut no_frames = snap.clone();
    no_frames.frames = None;
    let err = ReplayBuffer::from_snapshot_with(12, LAYOUT, buf.head(), &no_frames).unwrap_err();
    assert!(err.to_string().contains("holds no frames"), "{err}");
}

#[test]
fn pixels_that_are_not_bytes_or_not_a_stack_are_refused_and_nothing_is_stored() {
    let ts = episodes(5);
    let mut buf = ReplayBuffer::with_layout(8, LAYOUT);
    // ts[0] is a one-step episode; ts[1] starts the next, which ts[2] continues.
    push(&mut buf, &ts[0]).unwrap();
    push(&mut buf, &ts[1]).unwrap();
    let before = buf.snapshot();
    let mut half = ts[2].clone();
    half.3[LAYOUT.vector + 8] += 0.5;
    let err = push(&mut buf, &half).unwrap_err().to_string();
    assert!(err.contains("not an integer in 0..=255"), "{err}");
    let mut shuffled = ts[2].clone();
    // The oldest slot of the next stack no longer holds the frame it should.
    shuffled.3[LAYOUT.vector] = (shuffled.3[LAYOUT.vector] + 1.0) % 256.0;
    let err = push(&mut buf, &shuffled).unwrap_err().to_string();
    assert!(err.contains("replay next_obs: the stacked frames"), "{err}");
    let mut jump = ts[2].clone();
    let newest = LAYOUT.vector + 3 * (SHAPE.frames - 1);
    jump.0[newest] = (jump.0[newest] + 1.0) % 256.0;
    assert!(matches!(push(&mut buf, &jump), Err(ReplayError::ReplayDiscontinuity)));
    assert_eq!(buf.snapshot(), before, "a refused push stores nothing");
    push(&mut buf, &ts[2]).unwrap();
}
