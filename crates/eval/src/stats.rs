//! The statistics of an evaluation row: Wilson intervals, bootstrap intervals, quantiles.
//!
//! Their one home is `report::stats`, beside the report's IQM and bootstrap (one
//! implementation of each formula in the project); this module names them for the evaluator.

pub use report::stats::{QUANTILE_LEVELS, Z95, bootstrap_mean, quantile_sorted, quantiles, wilson};
