//! One worker process and its channels.

use super::PoolOptions;
use capfarm_shm::{CoordinatorLink, CoordinatorNode, ToWorker, UnitMsg};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A running worker: logical index, service slot, process, channels.
pub(crate) struct Slot {
    /// Logical worker index, `0..workers` (kept by a respawned worker).
    pub index: usize,
    pub child: Child,
    pub link: CoordinatorLink,
    pub ready: bool,
    pub in_flight: Vec<UnitMsg>,
    pub spawned: Instant,
    /// Set once Shutdown was sent.
    pub shutting_down: bool,
}

impl Slot {
    /// Creates the slot's services, then spawns the worker process.
    pub fn spawn(
        node: &CoordinatorNode,
        base: &str,
        index: usize,
        slot: usize,
        opts: &PoolOptions,
    ) -> Result<Self, String> {
        let link = CoordinatorLink::create(node, base, slot).map_err(|e| e.to_string())?;
        let mut cmd = Command::new(&opts.exe);
        cmd.args(&opts.args_before)
            .args(["--service", base, "--index", &slot.to_string()])
            .args(&opts.extra_args)
            .stdin(Stdio::null())
            // Own process group: a terminal's Ctrl-C reaches only the
            // coordinator, which then shuts the workers down cleanly.
            .process_group(0);
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start worker `{}`: {e}", opts.exe.display()))?;
        Ok(Slot {
            index,
            child,
            link,
            ready: false,
            in_flight: Vec::new(),
            spawned: Instant::now(),
            shutting_down: false,
        })
    }

    /// The worker's exit status if it has exited.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// The worker's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Tells the worker to finish (once).
    pub fn shutdown(&mut self) {
        if !self.shutting_down {
            self.shutting_down = true;
            if self.link.send(ToWorker::Shutdown).is_err() {
                let _ = self.child.kill();
            }
        }
    }

    /// Waits up to `grace` for the process to exit, then kills it; always
    /// reaps it (no zombie).
    pub fn reap(&mut self, grace: Duration) {
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if self.exited().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
