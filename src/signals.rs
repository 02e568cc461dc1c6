//! Ctrl-C and termination requests: SIGINT, SIGTERM (and SIGHUP) set one process-wide flag
//! that long-running loops (training, `wac fly`, `wac sitl`) poll, so they can finish the
//! current step, save, flush and exit cleanly.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static INSTALLED: OnceLock<bool> = OnceLock::new();

/// Install the handler once per process (later calls are no-ops). Returns whether handling
/// is active; if the platform refuses, loops simply never see a stop request.
pub fn install() -> bool {
    *INSTALLED.get_or_init(|| ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst)).is_ok())
}

/// Has a stop been requested?
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// Request a stop from inside the process (tests, and a failsafe exit path).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

/// Clear a stop request (tests, and after a handled stop inside one process).
pub fn clear() {
    STOP.store(false, Ordering::SeqCst);
}
