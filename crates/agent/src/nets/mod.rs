//! The Q-networks a value learner trains: the MLP trunk with its head and pixel encoder.

pub mod mlp;

#[cfg(test)]
mod encoder_tests;
