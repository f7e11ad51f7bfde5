//! What the end-to-end tests share.

use std::{
    process::Child,
    time::{Duration, Instant},
};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

/// A `tapmap` process a test started: SIGTERMed (then killed) when dropped, so it and its
/// children are stopped even when the test fails.
pub struct Stopped(pub Child);

impl Stopped {
    /// Waits for the process to exit; true when it succeeded. Panics after `timeout`.
    #[allow(dead_code)] // not every test binary that includes this module waits
    pub fn wait_success(&mut self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.0.try_wait() {
                return status.success();
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!("the process did not end within {timeout:?}");
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = kill(Pid::from_raw(self.0.id() as i32), Signal::SIGTERM);
            let deadline = Instant::now() + Duration::from_secs(20);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = self.0.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}
