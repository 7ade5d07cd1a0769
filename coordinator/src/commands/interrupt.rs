//! What Ctrl-C and SIGTERM do to a sweep, one owner (docs/reliability.md).
//!
//! From the moment a sweep holds its results file: while it only prepares
//! (stages, a pre-training of minutes, the worker pool's start), a signal
//! ends the process at once with exit 130, and removes the file if this
//! sweep created it (no unit can be in it); once units may be written
//! ([`Interrupts::units_may_run`]), a signal only sets the stop flag, so
//! the pool finishes its units in flight and the sweep ends resumably.

use crate::out::errln;
use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::{Handle, Signals};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// The end of the line a signal while preparing says about the results
/// file `out`: kept (it `existed`) or removed again.
pub fn kept_or_removed(out: &Path, existed: bool) -> String {
    if existed {
        format!("{} is kept as it was", out.display())
    } else {
        format!("{} is removed again", out.display())
    }
}

/// Undoes something the sweep holds (a queue lease) before the process
/// ends on a signal.
type Undo = Box<dyn FnOnce() + Send>;

/// While preparing: the files to remove on a signal (empty for a file
/// that existed), the line to say and what to undo. `None` once units may
/// run.
type Preparing = Option<(Vec<PathBuf>, String, Vec<Undo>)>;

/// The signal handling of one sweep; restores nothing on drop but stops
/// its thread (the process is about to end).
pub struct Interrupts {
    preparing: Arc<Mutex<Preparing>>,
    handle: Handle,
    thread: Option<JoinHandle<()>>,
}

impl Interrupts {
    /// Handles SIGINT and SIGTERM from now on. `remove`: the files this
    /// sweep created (removed if it is stopped before units may run);
    /// `said`: the one-line error shown then.
    pub fn install(
        stop: Arc<AtomicBool>,
        remove: Vec<PathBuf>,
        said: String,
    ) -> anyhow::Result<Interrupts> {
        let mut signals = Signals::new([SIGINT, SIGTERM])
            .map_err(|e| anyhow::anyhow!("installing the signal handlers: {e}"))?;
        let handle = signals.handle();
        let preparing: Arc<Mutex<Preparing>> =
            Arc::new(Mutex::new(Some((remove, said, Vec::new()))));
        let shared = Arc::clone(&preparing);
        let thread = std::thread::spawn(move || {
            for _ in signals.forever() {
                stop.store(true, Ordering::SeqCst);
                // Held until the process ends: `units_may_run` waits.
                let mut guard = shared.lock().unwrap_or_else(|p| p.into_inner());
                if let Some((remove, said, undo)) = guard.as_mut() {
                    for p in remove.iter() {
                        let _ = std::fs::remove_file(p);
                    }
                    for u in undo.drain(..) {
                        u();
                    }
                    errln!("error: {said}");
                    std::process::exit(130);
                }
            }
        });
        Ok(Interrupts {
            preparing,
            handle,
            thread: Some(thread),
        })
    }

    /// What a signal while preparing undoes before the process ends
    /// (after the files are removed); nothing once units may run.
    pub fn on_abort(&self, undo: impl FnOnce() + Send + 'static) {
        if let Some((_, _, u)) = self
            .preparing
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .as_mut()
        {
            u.push(Box::new(undo));
        }
    }

    /// From now on a signal only sets the stop flag (units may be in the
    /// file, and the pool finishes those in flight).
    pub fn units_may_run(&self) {
        *self.preparing.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }
}

impl Drop for Interrupts {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
