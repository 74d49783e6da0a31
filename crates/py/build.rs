//! Lets the installed extension find MuJoCo where the `mujoco==3.17.0` wheel puts it.
//!
//! pip installs `pushbench/_native*.so` and `mujoco/libmujoco.so.3.17.0` side by side in one
//! `site-packages`, so an rpath of `$ORIGIN/../mujoco` on the cdylib finds the very library
//! `scripts/setup-mujoco.sh` pins (same file, same sha256) without `.mujoco/` or
//! `LD_LIBRARY_PATH`. Linking uses `.mujoco/lib` in a set-up clone (`.cargo/config.toml`), or the
//! mujoco wheel of the build environment under pip (`python/pushbench_build.py`): both the same
//! file, which only needs the soname `libmujoco.so.3.17.0`.

fn main() {
    println!("cargo:rustc-cdylib-link-arg=-Wl,-rpath,$ORIGIN/../mujoco");
    println!("cargo:rerun-if-changed=build.rs");
}
