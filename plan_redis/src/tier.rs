//! The shared tier: candidate lists in Redis (thesis §5.3.3), one key per
//! query, namespaced by planner version and task; batched round-trips
//! (`MGET` of a query's whole family, pipelined `SET`s); on a lost
//! connection, local computation with reconnects under exponential back-off.

use crate::error::CacheError;
use crate::url::{redact, scrub};
use capfarm_planner::SharedTier;
use std::time::{Duration, Instant};

/// Connect / read / write timeout of one Redis operation.
const IO_TIMEOUT: Duration = Duration::from_millis(500);
/// First and largest pause before a reconnect attempt.
const BACKOFF_MIN: Duration = Duration::from_millis(50);
const BACKOFF_MAX: Duration = Duration::from_secs(10);

/// One process's connection to the shared tier.
pub(crate) struct RedisTier {
    client: redis::Client,
    conn: Option<redis::Connection>,
    url: String,
    redacted: String,
    prefix: String,
    backoff: Duration,
    next_try: Instant,
    warned: bool,
}

impl RedisTier {
    /// Connects (and pings) or explains why not.
    pub(crate) fn connect(url: &str, namespace: &str) -> Result<Self, CacheError> {
        let redacted = redact(url);
        if !url.starts_with("redis://") {
            return Err(CacheError::BadUrl {
                url: redacted,
                reason: "the scheme must be redis://".into(),
            });
        }
        let client = redis::Client::open(url).map_err(|e| CacheError::BadUrl {
            url: redacted.clone(),
            reason: scrub(&e.to_string(), url),
        })?;
        let mut tier = RedisTier {
            client,
            conn: None,
            url: url.to_string(),
            redacted,
            prefix: crate::key_prefix(namespace),
            backoff: BACKOFF_MIN,
            next_try: Instant::now(),
            warned: false,
        };
        tier.open().map_err(|reason| CacheError::Unreachable {
            url: tier.redacted.clone(),
            reason,
        })?;
        Ok(tier)
    }

    fn open(&mut self) -> Result<(), String> {
        let result = (|| {
            let mut c = self.client.get_connection_with_timeout(IO_TIMEOUT)?;
            c.set_read_timeout(Some(IO_TIMEOUT))?;
            c.set_write_timeout(Some(IO_TIMEOUT))?;
            redis::cmd("PING").query::<String>(&mut c)?;
            Ok::<_, redis::RedisError>(c)
        })();
        match result {
            Ok(c) => {
                self.conn = Some(c);
                self.backoff = BACKOFF_MIN;
                Ok(())
            }
            Err(e) => Err(scrub(&e.to_string(), &self.url)),
        }
    }

    /// The connection, reconnecting when the back-off allows; `None` while
    /// Redis is away.
    fn conn(&mut self) -> Option<&mut redis::Connection> {
        if self.conn.is_none() && Instant::now() >= self.next_try {
            if self.open().is_ok() {
                tracing::info!(url = %self.redacted, "plan cache: Redis is back; sharing plans again");
            } else {
                self.schedule_retry();
            }
        }
        self.conn.as_mut()
    }

    fn schedule_retry(&mut self) {
        self.next_try = Instant::now() + self.backoff;
        self.backoff = (self.backoff * 2).min(BACKOFF_MAX);
    }

    fn lost(&mut self, e: &redis::RedisError) {
        self.conn = None;
        self.schedule_retry();
        if !self.warned {
            self.warned = true;
            tracing::warn!(
                url = %self.redacted,
                error = %scrub(&e.to_string(), &self.url),
                "plan cache: lost Redis; computing plans locally (results unchanged), reconnecting with back-off"
            );
        }
    }

    fn key(&self, code: u32) -> String {
        format!("{}{code:08x}", self.prefix)
    }
}

impl SharedTier for RedisTier {
    /// One `MGET`; `None` while Redis is away.
    fn get_many(&mut self, codes: &[u32]) -> Option<Vec<Option<Vec<u8>>>> {
        let keys: Vec<String> = codes.iter().map(|&c| self.key(c)).collect();
        let conn = self.conn()?;
        match redis::cmd("MGET")
            .arg(&keys)
            .query::<Vec<Option<Vec<u8>>>>(conn)
        {
            Ok(v) if v.len() == keys.len() => Some(v),
            Ok(_) => None,
            Err(e) => {
                self.lost(&e);
                None
            }
        }
    }

    /// One pipelined round-trip of `SET`s; `false` while Redis is away.
    fn put_many(&mut self, entries: &[(u32, Vec<u8>)]) -> bool {
        if entries.is_empty() {
            return true;
        }
        let mut pipe = redis::pipe();
        for (code, value) in entries {
            pipe.cmd("SET")
                .arg(self.key(*code))
                .arg(value.as_slice())
                .ignore();
        }
        let Some(conn) = self.conn() else {
            return false;
        };
        match pipe.query::<()>(conn) {
            Ok(()) => true,
            Err(e) => {
                self.lost(&e);
                false
            }
        }
    }

    /// The URL, password redacted.
    fn describe(&self) -> String {
        self.redacted.clone()
    }
}
