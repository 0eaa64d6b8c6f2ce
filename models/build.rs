//! Builds the crate's C++ part (`csrc/`) against the libtorch that torch-sys links.
//!
//! torch-sys passes its libtorch library folder on as `DEP_TCH_LIBTORCH_LIB`; the headers sit beside it.
//! The C++ standard library ABI must be the one libtorch was built with: `LIBTORCH_CXX11_ABI`, which
//! deploy/setup writes into .cargo/config.toml, else the new ABI, which every PyTorch wheel since 2.7
//! uses.

use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=csrc");
    println!("cargo:rerun-if-env-changed=LIBTORCH_CXX11_ABI");
    let lib = PathBuf::from(
        env::var("DEP_TCH_LIBTORCH_LIB")
            .expect("torch-sys did not say where libtorch is (DEP_TCH_LIBTORCH_LIB)"),
    );
    let abi = env::var("LIBTORCH_CXX11_ABI").unwrap_or_else(|_| "1".to_owned());
    let include = lib
        .parent()
        .expect("libtorch's lib folder has a parent")
        .join("include");
    cc::Build::new()
        .cpp(true)
        .pic(true)
        .std("c++17")
        .opt_level(3)
        // As system headers, so that -Wall speaks of our file, not of libtorch's.
        .flag("-isystem")
        .flag(include.display().to_string())
        .flag("-isystem")
        .flag(include.join("torch/csrc/api/include").display().to_string())
        .define("_GLIBCXX_USE_CXX11_ABI", abi.as_str())
        // ATen's `at::parallel_for` is a header template that uses the thread pool only when compiled
        // with OpenMP (csrc/parallel.h); without it the kernels here ran on the calling thread while
        // libtorch's other thread waited. torch-sys already links libgomp, which resolves at run time
        // to the libgomp.so.1 that libtorch loads itself: one thread pool.
        .flag("-fopenmp")
        .flag("-Wall")
        .file("csrc/conv_leaky.cpp")
        .file("csrc/spectral_norm.cpp")
        .file("csrc/adam.cpp")
        .file("csrc/cpu_support.cpp")
        .compile("wsc_csrc");
}
