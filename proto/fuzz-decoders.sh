#!/usr/bin/env bash
# A long mutation-fuzzing run of every wire decoder (proto/tests/fuzz.rs), optimised, debug assertions
# kept so that an arithmetic overflow fails it. Usage: proto/fuzz-decoders.sh [MUTATIONS_PER_SEED (1000000)]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
WSC_FUZZ_ITERS=${1:-1000000} CARGO_PROFILE_RELEASE_DEBUG_ASSERTIONS=true \
  CARGO_PROFILE_RELEASE_OVERFLOW_CHECKS=true \
  cargo test --release -p wsc-proto --test fuzz -- --nocapture
