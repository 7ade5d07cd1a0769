//! The Redis Streams protocol of pull mode against a real redis-server
//! (started and stopped here, by pid, on a free loopback port): heartbeats
//! (XCLAIM … JUSTID) keep a long unit from being reclaimed and count no
//! delivery; a unit whose worker went silent is reclaimed (XAUTOCLAIM) with
//! its delivery counted; acknowledged units leave the pending list; dead
//! letters are listed.

use capfarm_cluster::params::QueueParams;
use capfarm_cluster::queue::Queue;
use capfarm_cluster::UnitId;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

struct Redis(Child, u16);

impl Redis {
    fn start() -> Redis {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = Command::new("redis-server")
            .args(["--port", &port.to_string(), "--bind", "127.0.0.1"])
            .args(["--save", "", "--appendonly", "no"])
            .stdout(Stdio::null())
            .spawn()
            .expect("redis-server runs (scripts/setup.sh installs it)");
        let r = Redis(child, port);
        for _ in 0..100 {
            if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
                return r;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("redis-server did not come up");
    }
    fn url(&self) -> String {
        format!("redis://127.0.0.1:{}/0", self.1)
    }
}

impl Drop for Redis {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn params() -> QueueParams {
    QueueParams {
        heartbeat_secs: 0.2,
        reclaim_heartbeats: 3,
        max_deliveries: 2,
        block_ms: 50,
        ack_wait_secs: 30.0,
    }
}

#[test]
fn heartbeats_keep_units_reclaim_takes_silent_ones_and_acks_end_them() {
    let redis = Redis::start();
    let io = Duration::from_secs(5);
    let mut coord = Queue::connect(&redis.url(), io).unwrap();
    coord.create("t", b"{}", &[1.0, 2.5], &params()).unwrap();
    let units: Vec<UnitId> = (0..2)
        .map(|u| UnitId {
            unit: u,
            config: u as u32,
            trial: 0,
            seed: 100 + u,
        })
        .collect();
    coord.publish(&units).unwrap();

    let mut a = Queue::connect(&redis.url(), io).unwrap();
    let no_stop = AtomicBool::new(false);
    let att = a.attach(Duration::from_secs(5), &no_stop).unwrap().unwrap();
    assert_eq!(att.tables, vec![1.0, 2.5]);
    assert_eq!(att.params, params());
    let mut b = Queue::connect(&redis.url(), io).unwrap();
    b.attach(Duration::from_secs(5), &no_stop).unwrap().unwrap();
    // Stopped (a signal), it attaches to nothing.
    let stopped = AtomicBool::new(true);
    assert!(b
        .attach(Duration::from_secs(5), &stopped)
        .unwrap()
        .is_none());

    let got = a.read_new("a", 2, 50).unwrap();
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].unit, units[0]);
    let entries: Vec<String> = got.iter().map(|d| d.entry.clone()).collect();
    // A long unit: A heartbeats both for longer than the reclaim idle time
    // (0.6 s); B may reclaim none of them.
    for _ in 0..6 {
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(a.heartbeat("a", &entries).unwrap(), entries);
        assert!(
            b.reclaim("b", 600, 10).unwrap().is_empty(),
            "a heartbeated unit was reclaimed"
        );
    }
    // A finishes unit 0 (the coordinator acknowledges it) and goes silent
    // on unit 1: B reclaims unit 1 alone, as its second delivery (the
    // heartbeats counted none).
    a.send_result("a", &got[0], Ok(b"result-0")).unwrap();
    let results = coord.read_results("0", 10, 50).unwrap();
    assert_eq!(results.len(), 1);
    assert_eq!(results[0].outcome, Ok(b"result-0".to_vec()));
    assert_eq!(results[0].unit, units[0]);
    coord.ack(&results).unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let re = b.reclaim("b", 600, 10).unwrap();
    assert_eq!(re.len(), 1, "{re:?}");
    assert_eq!((re[0].unit, re[0].deliveries), (units[1], 2));
    // A's heartbeat now finds the unit is B's: A stops claiming it.
    assert!(a.heartbeat("a", &entries).unwrap().is_empty());
    // Silent again: the third delivery exceeds max_deliveries = 2; the
    // worker dead-letters it, and the coordinator lists it.
    std::thread::sleep(Duration::from_millis(700));
    let again = a.reclaim("a", 600, 10).unwrap();
    assert_eq!(again[0].deliveries, 3);
    a.dead_letter(&again[0]).unwrap();
    let dead = coord.dead("0").unwrap();
    assert_eq!(dead.len(), 1);
    assert_eq!(dead[0].1, units[1]);
    assert!(
        a.reclaim("a", 0, 10).unwrap().is_empty(),
        "a dead letter stays pending"
    );
    coord.finish().unwrap();
    assert!(a.is_done().unwrap());
}

#[test]
fn of_two_coordinators_taking_the_lease_at_once_one_gets_it() {
    // Before, the lease was a GET then a SET: two coordinators starting at
    // once could both find it free and both serve the database.
    let redis = Redis::start();
    let io = Duration::from_secs(5);
    let rounds = 300;
    // Another host's coordinators (a pid of this host would be checked).
    let owner = |name: &str| format!("elsewhere.invalid 1 {name}");
    // The two takers and this thread, which frees the lease between rounds.
    let barrier = std::sync::Arc::new(std::sync::Barrier::new(3));
    let takers: Vec<_> = ["a", "b"]
        .into_iter()
        .map(|name| {
            let (url, barrier, me) = (redis.url(), barrier.clone(), owner(name));
            std::thread::spawn(move || {
                let mut q = Queue::connect(&url, io).unwrap();
                (0..rounds)
                    .map(|_| {
                        barrier.wait();
                        let got = q.take_lease(&me).unwrap().is_none();
                        barrier.wait(); // both have tried
                        barrier.wait(); // the lease is free again
                        got
                    })
                    .collect::<Vec<bool>>()
            })
        })
        .collect();
    let mut admin = Queue::connect(&redis.url(), io).unwrap();
    for _ in 0..rounds {
        barrier.wait();
        barrier.wait();
        for name in ["a", "b"] {
            admin.release_lease(&owner(name)).unwrap();
        }
        assert_eq!(admin.lease_holder().unwrap(), None, "released");
        barrier.wait();
    }
    let won: Vec<Vec<bool>> = takers.into_iter().map(|t| t.join().unwrap()).collect();
    for r in 0..rounds {
        let winners = won.iter().filter(|w| w[r]).count();
        assert_eq!(
            winners, 1,
            "round {r}: {winners} coordinators took the lease"
        );
    }
    // The holder renews; the other one's renewal is refused, its release
    // leaves the lease alone.
    let mut a = Queue::connect(&redis.url(), io).unwrap();
    let mut b = Queue::connect(&redis.url(), io).unwrap();
    assert_eq!(a.take_lease(&owner("a")).unwrap(), None);
    assert_eq!(b.take_lease(&owner("b")).unwrap(), Some(owner("a")));
    a.renew_lease(&owner("a")).unwrap();
    let e = b.renew_lease(&owner("b")).unwrap_err().to_string();
    assert!(
        e.contains("another coordinator (elsewhere.invalid 1 a) took"),
        "{e}"
    );
    b.release_lease(&owner("b")).unwrap();
    assert_eq!(a.lease_holder().unwrap(), Some(owner("a")));
}

#[test]
fn reclaim_finds_a_silent_unit_behind_many_live_ones() {
    // One XAUTOCLAIM looks at 10 × COUNT pending entries: before, a dead
    // worker's unit behind more live ones than that was not reclaimed
    // until enough of them were acknowledged.
    let redis = Redis::start();
    let io = Duration::from_secs(5);
    let mut coord = Queue::connect(&redis.url(), io).unwrap();
    coord.create("t", b"{}", &[1.0], &params()).unwrap();
    let units: Vec<UnitId> = (0..25)
        .map(|u| UnitId {
            unit: u,
            config: u as u32,
            trial: 0,
            seed: u,
        })
        .collect();
    coord.publish(&units).unwrap();
    let no_stop = AtomicBool::new(false);
    let attach = || {
        let mut q = Queue::connect(&redis.url(), io).unwrap();
        q.attach(Duration::from_secs(5), &no_stop).unwrap().unwrap();
        q
    };
    let (mut live, mut dead, mut other) = (attach(), attach(), attach());
    let held = live.read_new("live", 24, 50).unwrap();
    assert_eq!(held.len(), 24);
    let silent = dead.read_new("dead", 1, 50).unwrap();
    assert_eq!(silent[0].unit.unit, 24);
    std::thread::sleep(Duration::from_millis(400));
    let entries: Vec<String> = held.iter().map(|d| d.entry.clone()).collect();
    assert_eq!(live.heartbeat("live", &entries).unwrap().len(), 24);
    let re = other.reclaim("other", 300, 1).unwrap();
    assert_eq!(re.len(), 1, "the silent unit was not reclaimed");
    assert_eq!(re[0].unit.unit, 24);
    assert_eq!(re[0].deliveries, 2);
}
