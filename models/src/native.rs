//! Calling the crate's C++ part (`models/csrc/`): its entry points take tch's tensor handles and
//! return null on success (those that make a tensor write its new handle to an out pointer first), or
//! libtorch's error message, to be released with `free`.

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
    // SAFETY: as the caller promises; on success `out` is a new handle that nothing else owns.
    unsafe {
        run(what, || call(&mut out));
        Tensor::from_ptr(out)
    }
}

/// Runs one entry point that returns no tensor.
///
/// # Panics
/// As [`tensor_from`].
///
/// # Safety
/// `call` must invoke an entry point with those conventions, passing handles of tensors that stay live
/// for the call.
pub(crate) unsafe fn run(what: &str, call: impl FnOnce() -> *mut c_char) {
    let error = call();
    if !error.is_null() {
        // SAFETY: by the conventions, a non-null result is a C string from strdup.
        let message = unsafe { take_string(error) };
        panic!("{what}: {message}");
    }
}

/// The text of a C string an entry point made with `strdup`, which is then freed.
///
/// # Safety
/// `text` must be a non-null, NUL-terminated string from `strdup` that nothing else frees.
pub(crate) unsafe fn take_string(text: *mut c_char) -> String {
    // SAFETY: as the caller promises.
    unsafe {
        let owned = CStr::from_ptr(text).to_string_lossy().into_owned();
        libc::free(text.cast());
        owned
    }
}
