//! Calling the crate's C++ part (`models/csrc/`): its entry points take tch's tensor handles, write a
//! new handle on success and return null, or return libtorch's error message (to be released with
//! `free`).

use std::ffi::{c_char, CStr};

use tch::Tensor;
use torch_sys::C_tensor;

/// Runs one entry point and takes ownership of the tensor it returns.
///
/// # Panics
/// As tch's own operations do, with libtorch's message prefixed by `what`, when the call fails.
///
/// # Safety
/// `call` must invoke an entry point with those conventions, passing handles of tensors that stay live
/// for the call and the out pointer it is given.
pub(crate) unsafe fn tensor_from(
    what: &str,
    call: impl FnOnce(*mut *mut C_tensor) -> *mut c_char,
) -> Tensor {
    let mut out: *mut C_tensor = std::ptr::null_mut();
    let error = call(&mut out);
    // SAFETY: by the conventions, a non-null result is a C string from strdup, and otherwise `out` is
    // a new handle that nothing else owns.
    unsafe {
        if !error.is_null() {
            let message = CStr::from_ptr(error).to_string_lossy().into_owned();
            libc::free(error.cast());
            panic!("{what}: {message}");
        }
        Tensor::from_ptr(out)
    }
}
