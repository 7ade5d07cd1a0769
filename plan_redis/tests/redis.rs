//! The Redis tier against a real redis-server. Needs
//! `CAPFARM_TEST_REDIS_URL` (`bash scripts/redis-test-server.sh start`);
//! fails, never skips, without it.

use capfarm_plan_redis::{redis_key, CacheError};
use capfarm_planner::board::{decode_index, is_valid, BLUE, EMPTY, ORANGE, RED};
use capfarm_planner::plan::compute;
use capfarm_planner::{
    encode_value, CacheSettings, Command, Intent, Move, Perception, Plan, Query,
};
use std::process::Command as Proc;
use std::time::Duration;

fn url() -> String {
    let url = std::env::var("CAPFARM_TEST_REDIS_URL").expect(
        "CAPFARM_TEST_REDIS_URL is unset: start a server with `bash scripts/redis-test-server.sh start` and export \
         the URL it prints",
    );
    admin(&url); // fails loudly when unreachable
    url
}

fn admin(url: &str) -> redis::Connection {
    redis::Client::open(url)
        .and_then(|c| c.get_connection_with_timeout(Duration::from_secs(2)))
        .unwrap_or_else(|e| panic!("CAPFARM_TEST_REDIS_URL={url} is unreachable: {e}"))
}

/// A namespace of our own, so that parallel tests never share keys.
fn ns(test: &str) -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!("test-{test}-{}-{t}", std::process::id())
}

fn settings(url: &str, local_capacity: usize) -> CacheSettings {
    CacheSettings {
        redis_url: Some(url.to_string()),
        local_capacity,
    }
}

fn q(l: [u8; 6], cmd: Command) -> Query {
    Query::new(&l, Perception::Full, cmd, Intent::Improve)
}

#[test]
fn hits_and_misses_are_counted_per_tier() {
    let (url, ns) = (url(), ns("hits"));
    let q1 = q(
        [RED, EMPTY, BLUE, EMPTY, EMPTY, ORANGE],
        Command::Place(BLUE),
    );
    let q2 = q([RED, EMPTY, BLUE, EMPTY, EMPTY, ORANGE], Command::Swap(RED));
    let a = capfarm_plan_redis::connect(&settings(&url, 1024), &ns).unwrap();
    assert_eq!(*a.candidates(&q1), *compute(&q1));
    assert_eq!(*a.candidates(&q1), *compute(&q1));
    let s = a.stats();
    assert_eq!(
        (s.misses, s.local_hits, s.redis_hits, s.rejected),
        (1, 1, 0, 0),
        "{s:?}"
    );

    let b = capfarm_plan_redis::connect(&settings(&url, 1024), &ns).unwrap();
    assert_eq!(*b.candidates(&q1), *compute(&q1));
    assert_eq!(
        *b.candidates(&q2),
        *compute(&q2),
        "prefetched with q1's family"
    );
    let s = b.stats();
    assert_eq!(
        (s.misses, s.local_hits, s.redis_hits, s.rejected),
        (0, 1, 1, 0),
        "{s:?}"
    );
}

#[test]
fn poisoned_entries_are_rejected_counted_and_overwritten() {
    let (url, ns) = (url(), ns("poison"));
    let garbage = q([RED, RED, EMPTY, EMPTY, EMPTY, EMPTY], Command::Place(BLUE));
    let illegal = q(
        [BLUE, EMPTY, EMPTY, EMPTY, EMPTY, RED],
        Command::Place(ORANGE),
    );
    // Well-formed, but it places into an occupied slot.
    let bad_plan = vec![Plan {
        mv: Move::Place {
            slot: 0,
            colour: ORANGE,
        },
        l_e_after: 4,
    }];
    let mut con = admin(&url);
    let _: () = redis::cmd("SET")
        .arg(redis_key(&ns, &garbage))
        .arg(b"\x07not a plan list".as_slice())
        .query(&mut con)
        .unwrap();
    let _: () = redis::cmd("SET")
        .arg(redis_key(&ns, &illegal))
        .arg(encode_value(&bad_plan))
        .query(&mut con)
        .unwrap();

    let cache = capfarm_plan_redis::connect(&settings(&url, 1024), &ns).unwrap();
    assert_eq!(*cache.candidates(&garbage), *compute(&garbage));
    assert_eq!(*cache.candidates(&illegal), *compute(&illegal));
    let s = cache.stats();
    assert_eq!((s.rejected, s.misses, s.redis_hits), (2, 2, 0), "{s:?}");
    for query in [garbage, illegal] {
        let stored: Vec<u8> = redis::cmd("GET")
            .arg(redis_key(&ns, &query))
            .query(&mut con)
            .unwrap();
        assert_eq!(
            stored,
            encode_value(&compute(&query)),
            "overwritten with the right list"
        );
    }
    let again = capfarm_plan_redis::connect(&settings(&url, 1024), &ns).unwrap();
    again.candidates(&garbage);
    again.candidates(&illegal);
    assert_eq!((again.stats().rejected, again.stats().redis_hits), (0, 2));
}

/// Issue 12, item 1: a value that passes every per-plan check but is not
/// the planner's whole list (one plan of several, or none) would change
/// which move a unit's RNG picks. Such values are rejected and replaced.
#[test]
fn well_formed_but_incomplete_entries_are_rejected_and_replaced() {
    let (url, ns) = (url(), ns("incomplete"));
    // Layouts whose greedy answer has several equally good plans.
    let many: Vec<Query> = (0..4096)
        .map(decode_index)
        .filter(is_valid)
        .flat_map(|l| {
            [Command::Place(RED), Command::AnyMove { swaps: true }]
                .map(|c| Query::new(&l, Perception::Full, c, Intent::Improve))
        })
        .filter(|q| compute(q).len() >= 2)
        .take(2)
        .collect();
    assert_eq!(many.len(), 2, "no query with several candidates");
    let (first_only, empty) = (many[0], many[1]);
    let mut con = admin(&url);
    for (query, value) in [
        (first_only, encode_value(&compute(&first_only)[..1])),
        (empty, encode_value(&[])),
    ] {
        let _: () = redis::cmd("SET")
            .arg(redis_key(&ns, &query))
            .arg(value)
            .query(&mut con)
            .unwrap();
    }
    let cache = capfarm_plan_redis::connect(&settings(&url, 1024), &ns).unwrap();
    assert_eq!(*cache.candidates(&first_only), *compute(&first_only));
    assert_eq!(*cache.candidates(&empty), *compute(&empty));
    assert_eq!(cache.stats().rejected, 2, "{:?}", cache.stats());
    for query in [first_only, empty] {
        let stored: Vec<u8> = redis::cmd("GET")
            .arg(redis_key(&ns, &query))
            .query(&mut con)
            .unwrap();
        assert_eq!(stored, encode_value(&compute(&query)), "replaced");
    }
}

/// Captured log output.
#[derive(Clone, Default)]
struct Log(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Log {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for Log {
    type Writer = Log;
    fn make_writer(&'a self) -> Log {
        self.clone()
    }
}

#[test]
fn redis_killed_mid_run_changes_nothing() {
    url(); // the shared server is part of the contract, even if unused here
    let server = capfarm_plan_redis::PrivateRedis::start(&[]).unwrap();
    let private = server.url();
    // No in-process tier: every lookup goes to Redis while it lives.
    let cache = capfarm_plan_redis::connect(&settings(&private, 0), "kill").unwrap();
    let layouts: Vec<_> = (0..4096)
        .map(decode_index)
        .filter(is_valid)
        .step_by(5)
        .collect();
    let (first, second) = layouts.split_at(layouts.len() / 2);
    for l in first {
        let query = q(*l, Command::AnyMove { swaps: true });
        assert_eq!(*cache.candidates(&query), *compute(&query));
    }
    let before = cache.stats();
    drop(server);
    let log = Log::default();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(log.clone())
        .with_ansi(false)
        .finish();
    tracing::subscriber::with_default(subscriber, || {
        for l in second.iter().chain(first) {
            let query = q(*l, Command::AnyMove { swaps: true });
            assert_eq!(*cache.candidates(&query), *compute(&query));
        }
    });
    let text = String::from_utf8(log.0.lock().unwrap().clone()).unwrap();
    assert_eq!(
        text.matches("lost Redis").count(),
        1,
        "warned exactly once: {text}"
    );
    assert!(text.contains("WARN"), "{text}");
    let after = cache.stats();
    assert_eq!(after.lookups(), (first.len() * 2 + second.len()) as u64);
    assert_eq!(
        after.redis_hits, before.redis_hits,
        "nothing can come from a dead Redis"
    );
    assert_eq!(
        after.misses - before.misses,
        (first.len() + second.len()) as u64
    );
}

#[test]
fn acl_user_works_and_the_password_never_shows() {
    let url = url();
    let mut con = admin(&url);
    let user = format!("capfarm_t{}", std::process::id());
    let password = "Sup3r-Secret-pw";
    let _: () = redis::cmd("ACL")
        .arg(
            &[
                "SETUSER",
                &user,
                "reset",
                "on",
                &format!(">{password}"),
                "~capfarm:*",
                "+@all",
            ][..],
        )
        .query(&mut con)
        .unwrap();
    let hostport = url
        .trim_start_matches("redis://")
        .trim_end_matches("/0")
        .to_string();
    let good = format!("redis://{user}:{password}@{hostport}/0");
    let ns = ns("acl");
    let query = q(
        [EMPTY, BLUE, EMPTY, RED, EMPTY, EMPTY],
        Command::Place(BLUE),
    );
    {
        let a = capfarm_plan_redis::connect(&settings(&good, 64), &ns).unwrap();
        a.candidates(&query);
        let b = capfarm_plan_redis::connect(&settings(&good, 64), &ns).unwrap();
        assert_eq!(*b.candidates(&query), *compute(&query));
        assert_eq!(b.stats().redis_hits, 1);
        let shown = format!("{:?} {:?}", b, b.shared_tier());
        assert!(
            !shown.contains(password) && shown.contains("***"),
            "{shown}"
        );
    }
    let wrong = "Wr0ng-Passw0rd-xyz";
    let err = capfarm_plan_redis::connect(
        &settings(&format!("redis://{user}:{wrong}@{hostport}/0"), 64),
        &ns,
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, CacheError::Unreachable { .. }), "{msg}");
    assert!(!msg.contains(wrong) && !msg.contains(password), "{msg}");
    assert!(
        msg.contains(&format!("redis://{user}:***@{hostport}/0")),
        "{msg}"
    );
    let _: () = redis::cmd("ACL")
        .arg(&["DELUSER", &user][..])
        .query(&mut con)
        .unwrap();
}

#[test]
fn unreachable_redis_is_one_clear_error() {
    url();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let bad = format!("redis://someone:pa55word@127.0.0.1:{port}/0");
    let msg = capfarm_plan_redis::connect(&settings(&bad, 64), "x")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains(&format!("redis://someone:***@127.0.0.1:{port}/0")),
        "{msg}"
    );
    assert!(
        msg.contains("redis-server") && msg.contains("in-process"),
        "{msg}"
    );
    assert!(!msg.contains("pa55word") && !msg.contains('\n'), "{msg}");
    let not_redis =
        capfarm_plan_redis::connect(&settings("http://127.0.0.1:1/0", 64), "x").unwrap_err();
    assert!(
        matches!(not_redis, CacheError::BadUrl { .. }),
        "{not_redis}"
    );
}

#[test]
fn two_processes_share_one_redis() {
    let (url, ns) = (url(), ns("procs"));
    let probe = |from: &str, to: &str| {
        let out = Proc::new(env!("CARGO_BIN_EXE_capfarm-plan-probe"))
            .args([&url, &ns, from, to])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let line = String::from_utf8(out.stdout).unwrap();
        let field = |k: &str| -> String {
            line.split_whitespace()
                .find_map(|f| f.strip_prefix(&format!("{k}=")))
                .unwrap()
                .to_string()
        };
        (
            field("redis_hits").parse::<u64>().unwrap(),
            field("misses").parse::<u64>().unwrap(),
            field("digest"),
        )
    };
    let (hits1, misses1, digest1) = probe("0", "300");
    assert_eq!(hits1, 0);
    assert!(misses1 > 0);
    let (hits2, misses2, digest2) = probe("0", "300");
    assert_eq!(
        (hits2, misses2),
        (misses1, 0),
        "the second process finds the first one's entries"
    );
    assert_eq!(digest1, digest2);
}
