//! Fault injection for tests and fault drills: panics armed in the controllers' actors, so the
//! supervisor's restart strategy can be exercised on a real law. Nothing is armed unless a
//! caller arms it; when nothing is, a controller pays one atomic load per evaluation.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use cb_services::ControllerSpec;

/// Whether any fault is armed (read before taking the lock).
static ARMED: AtomicBool = AtomicBool::new(false);
/// Armed panics: a controller and how many of its evaluations are left to panic.
static PANICS: Mutex<Vec<(ControllerSpec, u64)>> = Mutex::new(Vec::new());

/// From now on, the next `times` evaluations of `controller` (as its law names it, in any law
/// of this process) panic in the controller's actor; `u64::MAX` for every one until
/// [`disarm`]. Arming a controller again replaces its count.
pub fn panic_controller(controller: &ControllerSpec, times: u64) {
    let mut panics = PANICS.lock().unwrap_or_else(|e| e.into_inner());
    panics.retain(|(c, _)| c != controller);
    if times > 0 {
        panics.push((controller.clone(), times));
    }
    ARMED.store(!panics.is_empty(), Ordering::Release);
}

/// Disarms the panics armed for `controller`.
pub fn disarm(controller: &ControllerSpec) {
    panic_controller(controller, 0);
}

/// Panics if a panic is armed for `controller` (called in the controller's actor, under its
/// `catch_unwind`).
pub(super) fn check(controller: &ControllerSpec) {
    if !ARMED.load(Ordering::Acquire) {
        return;
    }
    let fire = {
        let mut panics = PANICS.lock().unwrap_or_else(|e| e.into_inner());
        match panics.iter_mut().find(|(c, _)| c == controller) {
            Some((_, left)) => {
                // An armed count is never 0 (it is removed when it gets there).
                if *left != u64::MAX {
                    *left -= 1;
                }
                if *left == 0 {
                    panics.retain(|(c, _)| c != controller);
                    ARMED.store(!panics.is_empty(), Ordering::Release);
                }
                true
            }
            None => false,
        }
    };
    if fire {
        panic!("a fault armed for {controller}");
    }
}
