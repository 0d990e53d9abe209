//! SIGTERM/SIGINT as a flag, for the blocking iceoryx2 loops (the learner's server): the
//! handler only stores into an atomic, which is async-signal-safe.

use std::sync::atomic::{AtomicBool, Ordering};

static TERMINATION: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    TERMINATION.store(true, Ordering::Release);
}

/// Installs handlers for SIGTERM and SIGINT that set [`termination_flag`].
pub fn install_termination_handler() -> std::io::Result<&'static AtomicBool> {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: `on_signal` only stores into a static atomic; sigaction with a zeroed
        // struct and an empty mask is the documented way to install a plain handler.
        let rc = unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(sig, &action, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(termination_flag())
}

/// True once SIGTERM or SIGINT arrived (after [`install_termination_handler`]).
pub fn termination_flag() -> &'static AtomicBool {
    &TERMINATION
}
