//! Errors of the plan cache; every message is one line and never holds a
//! password.

/// Why a plan cache could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// The `--plan-cache` URL is not a Redis URL.
    #[error("plan cache: bad Redis URL `{url}`: {reason} (expected redis://[user:password@]host:port/db)")]
    BadUrl {
        /// The URL, password redacted.
        url: String,
        /// What is wrong.
        reason: String,
    },
    /// No Redis answered at the URL.
    #[error(
        "plan cache: cannot reach Redis at {url}: {reason}; start one (e.g. `redis-server --port <port> --save '' \
         --appendonly no`, or `bash scripts/redis-test-server.sh start`), or use `--plan-cache memory` (the \
         default: an in-process cache per worker, same results)"
    )]
    Unreachable {
        /// The URL, password redacted.
        url: String,
        /// What went wrong (password scrubbed).
        reason: String,
    },
}

/// Why a private `redis-server` ([`crate::PrivateRedis`]) did not start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The system gave no free loopback port.
    #[error("no free loopback port: {0}")]
    NoFreePort(#[source] std::io::Error),
    /// `redis-server` could not be run.
    #[error("cannot start redis-server ({0}); install it (Debian: redis-server)")]
    CannotStart(#[source] std::io::Error),
    /// It ran but did not accept connections in time.
    #[error("redis-server on port {port} did not come up in {seconds} s")]
    NotUp {
        /// Its port on 127.0.0.1.
        port: u16,
        /// How long it was given.
        seconds: u64,
    },
}
