//! One worker process and its channels.

use super::{PoolError, PoolOptions};
use crate::WorkerSlot;
use capfarm_shm::{CoordinatorLink, CoordinatorNode, ToWorker, UnitId};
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
    pub in_flight: Vec<UnitId>,
    pub spawned: Instant,
    /// Set once Shutdown was sent.
    pub shutting_down: bool,
    /// When the worker last delivered a result or, idle before, was given
    /// a unit: a busy worker silent for too long since is hung.
    pub last_progress: Instant,
}

impl Slot {
    /// Creates the slot's services, then spawns the worker process.
    pub fn spawn(
        node: &CoordinatorNode,
        base: &str,
        index: usize,
        slot: usize,
        opts: &PoolOptions,
    ) -> Result<Self, PoolError> {
        let link = CoordinatorLink::create(node, base, slot)?;
        let mut cmd = Command::new(&opts.exe);
        let args = WorkerSlot {
            service: base.to_string(),
            index: slot,
            prefault: opts.prefault,
        };
        cmd.args(&opts.args_before)
            .args(args.to_args())
            .envs(opts.env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            // Own process group: a terminal's Ctrl-C reaches only the
            // coordinator, which then shuts the workers down cleanly.
            .process_group(0);
        // No worker outlives the coordinator, not even one still waiting
        // to attach (it does not watch the coordinator yet): the kernel
        // kills it when the spawning thread's process dies
        // (docs/reliability.md). The pool lives on one thread for its
        // whole life.
        let parent = std::process::id();
        // SAFETY: only async-signal-safe calls (prctl, getppid, _exit)
        // between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() as u32 != parent {
                    libc::_exit(0);
                }
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|source| PoolError::Spawn {
            exe: opts.exe.clone(),
            source,
        })?;
        Ok(Slot {
            index,
            child,
            link,
            ready: false,
            in_flight: Vec::new(),
            spawned: Instant::now(),
            shutting_down: false,
            last_progress: Instant::now(),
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

    /// Tells the worker to finish (once). A worker that is not ready yet
    /// holds no unit and might never read the message: it is killed.
    pub fn shutdown(&mut self) {
        if !self.shutting_down {
            self.shutting_down = true;
            if !self.ready || self.link.send(ToWorker::Shutdown).is_err() {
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
