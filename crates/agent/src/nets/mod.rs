//! The Q-networks value learners train, and what sits over their output.
//!
//! Why apart from the learners: a network knows its forward pass, its TD step on a given batch
//! and its parameters, never a replay buffer or a schedule. [`qnet`] is the interface a learner
//! talks to; [`mlp`] the CPU network (the `nn` trunk, a pixel encoder in front, a [`head`]
//! over it); [`distributional`] the supports a value may be spread on.

pub mod distributional;
pub mod head;
pub mod mlp;
pub mod qnet;

#[cfg(test)]
mod encoder_tests;
