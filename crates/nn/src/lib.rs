//! A network toolkit that knows no reinforcement learning.
//!
//! Why a crate of its own: layers, losses and the optimizer are tested against f64 finite
//! differences and their definitions, with no learner in sight, and every learner builds on the
//! same pieces. Nothing here knows a replay buffer, a target network or an environment.
//!
//! - [`gemm`]: the one matrix product ([`gemm::gemm`]) and the floor it sets
//!   ([`gemm::sgemm_gflops`]);
//! - [`parallel`]: the [`parallel::Crew`] that lets a second thread take one of two parts with
//!   fixed boundaries, so the bytes never depend on who ran which part;
//! - [`mlp`] (the linear trunk, with [`layers`]' LayerNorm and noisy weights), [`conv`] and
//!   [`encoder`] (convolutions over stacked frames, DrQ's shift);
//! - [`loss`], [`adam`] (with global-norm clipping), [`init`], [`seed`] (streams and their saved
//!   positions) and [`tensors`] (named tensors in safetensors files).
//!
//! Bytes are a function of the inputs and seeds, for any thread count.

pub mod adam;
pub mod conv;
pub mod encoder;
pub mod error;
pub mod gemm;
pub mod init;
pub mod layers;
pub mod loss;
pub mod mlp;
pub mod parallel;
pub mod seed;
pub mod tensors;

pub use adam::Adam;
pub use error::NnError;
pub use loss::Loss;
pub use mlp::{Activations, Mlp, TrunkOptions};
pub use tensors::{NamedTensor, TensorReader, TensorWriter};
