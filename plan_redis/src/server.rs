//! A private `redis-server` on a free loopback port, stopped on drop: for
//! `capfarm bench plan-cache` and for the tests that need a server of their
//! own (to kill it mid-run, or to give it a password). The shared test
//! server of `make test` is `scripts/redis-test-server.sh`.

use crate::ServerError;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a private server is given to accept connections.
const STARTUP: Duration = Duration::from_secs(5);

/// A running private server.
pub struct PrivateRedis {
    child: Child,
    port: u16,
}

impl PrivateRedis {
    /// Starts `redis-server` (no persistence) with `extra` arguments, e.g.
    /// `["--requirepass", "pw"]`, and waits until it accepts connections.
    pub fn start(extra: &[&str]) -> Result<PrivateRedis, ServerError> {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(ServerError::NoFreePort)?
            .port();
        let child = Command::new("redis-server")
            .args(["--port", &port.to_string(), "--bind", "127.0.0.1"])
            .args(["--save", "", "--appendonly", "no"])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(ServerError::CannotStart)?;
        let server = PrivateRedis { child, port };
        let deadline = Instant::now() + STARTUP;
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            if Instant::now() > deadline {
                return Err(ServerError::NotUp {
                    port,
                    seconds: STARTUP.as_secs(),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(server)
    }

    /// Its port on 127.0.0.1.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// `redis://127.0.0.1:<port>/0` (without a password).
    pub fn url(&self) -> String {
        format!("redis://127.0.0.1:{}/0", self.port)
    }

    /// Kills the server now (SIGKILL) and reaps it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for PrivateRedis {
    fn drop(&mut self) {
        self.kill();
    }
}
