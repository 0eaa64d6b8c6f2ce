//! Rasteriser threading for Mesa's software renderer (llvmpipe), which is what headless EGL uses on
//! machines without a GPU.
//!
//! llvmpipe hands each frame to a pool of rasteriser threads by default. For 48x48 frames the hand-off
//! costs more than the drawing: measured here (2 cores), a push1 frame took 0.16 ms with the default
//! pool and 0.05 ms with `LP_NUM_THREADS=0` (draw on the calling thread). Many single-threaded actor
//! processes are also the parallelism wsc wants, so binaries opt into synchronous rasterisation.

/// Sets `LP_NUM_THREADS=0` unless the user chose a value. Call it first thing in `main`, before any
/// thread exists (changing the environment while other threads may read it is a data race) and before
/// the first [`crate::Env`] opens its EGL context (Mesa reads the variable then).
pub fn prefer_synchronous_rasteriser() {
    if std::env::var_os("LP_NUM_THREADS").is_none() {
        std::env::set_var("LP_NUM_THREADS", "0");
    }
}
