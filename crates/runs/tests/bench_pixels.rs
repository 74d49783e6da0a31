//! `bench pixels`' measurement returns finite positive figures from real renders of real
//! episodes (no time is asserted). Fails where no GL context can be made, unless
//! PUSHBENCH_SKIP_VIDEO=1.

#[path = "../../../tests/common/mod.rs"]
mod common;

#[test]
fn the_pixel_measurement_returns_data_from_real_renders() {
    let config = task::pixels::PixelConfig { width: 32, height: 32, frames: 2 };
    match runs::bench::pixel_rates(config, 120, 1) {
        Ok(r) => {
            assert!(r.physics_s.is_finite() && r.physics_s > 0.0, "{r:?}");
            assert!(r.observe_s.is_finite() && r.observe_s > 0.0, "{r:?}");
        }
        Err(runs::RunsError::Task(task::TaskError::Sim(sim::SimError::Render(e)))) => {
            common::cannot_run(
                "the_pixel_measurement_returns_data_from_real_renders",
                "PUSHBENCH_SKIP_VIDEO",
                &e,
            );
        }
        Err(e) => panic!("{e}"),
    }
}
