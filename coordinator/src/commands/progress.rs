//! Progress of a sweep: an indicatif bar on a terminal, plain periodic
//! lines otherwise, nothing with `--quiet`.

use crate::out::errln;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Reports units done / total, ETA and aggregate env steps/s.
pub struct Progress {
    bar: Option<ProgressBar>,
    plain: bool,
    todo: usize,
    done: usize,
    failed: usize,
    env_steps: u64,
    started: Instant,
    last_line: Instant,
}

impl Progress {
    /// `todo` units to run now, `already` done before.
    pub fn new(todo: usize, already: usize, quiet: bool) -> Progress {
        let terminal = std::io::stderr().is_terminal();
        let bar = (!quiet && terminal).then(|| {
            let b = ProgressBar::new((todo + already) as u64);
            b.set_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} units  {msg}  ETA {eta}")
                    .expect("valid template"),
            );
            b.set_position(already as u64);
            b.enable_steady_tick(Duration::from_millis(200));
            b
        });
        Progress {
            bar,
            plain: !quiet && !terminal,
            todo,
            done: 0,
            failed: 0,
            env_steps: 0,
            started: Instant::now(),
            last_line: Instant::now(),
        }
    }

    fn rate(&self) -> String {
        rate_text(self.env_steps as f64 / self.started.elapsed().as_secs_f64().max(1e-9))
    }

    /// One unit finished with `env_steps` steps.
    pub fn unit_done(&mut self, env_steps: u64) {
        self.done += 1;
        self.env_steps += env_steps;
        if let Some(b) = &self.bar {
            b.inc(1);
            b.set_message(self.rate());
        }
    }

    /// One unit failed.
    pub fn unit_failed(&mut self) {
        self.failed += 1;
    }

    /// A message above the bar (or a plain line).
    pub fn note(&self, msg: String) {
        match &self.bar {
            Some(b) => b.println(msg),
            None => errln!("{msg}"),
        }
    }

    /// Called often; prints a plain line every 10 s when not on a terminal.
    pub fn tick(&mut self) {
        if self.plain && self.last_line.elapsed() >= Duration::from_secs(10) {
            self.last_line = Instant::now();
            let secs = self.started.elapsed().as_secs_f64();
            let left = self.todo.saturating_sub(self.done + self.failed);
            errln!(
                "{}",
                plain_line(self.done, self.todo, left, secs, &self.rate())
            );
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// The plain progress line: `done` of `todo` units after `secs`, `left`
/// still to run. Before the first unit ends there is no rate and no ETA to
/// give (units are running), so the line says so.
fn plain_line(done: usize, todo: usize, left: usize, secs: f64, rate: &str) -> String {
    if done == 0 {
        return format!("progress: 0/{todo} units, the first still running ({secs:.0} s)");
    }
    let eta = secs / done as f64 * left as f64;
    format!("progress: {done}/{todo} units, {rate}, ETA {eta:.0} s")
}

/// An env-step rate for people: `21.3 M env steps/s` for the tabular
/// farm's millions, `3210 env steps/s` below 100,000 (a DQN sweep, whose
/// rate would read `0.0 M`).
pub fn rate_text(steps_per_sec: f64) -> String {
    if steps_per_sec >= 1e5 {
        format!("{:.1} M env steps/s", steps_per_sec / 1e6)
    } else {
        format!("{steps_per_sec:.0} env steps/s")
    }
}

#[cfg(test)]
mod tests {
    use super::{plain_line, rate_text};

    #[test]
    fn the_plain_line_gives_an_eta_once_a_unit_is_done() {
        assert_eq!(
            plain_line(0, 108, 108, 10.2, "0 env steps/s"),
            "progress: 0/108 units, the first still running (10 s)"
        );
        assert_eq!(
            plain_line(27, 108, 81, 30.0, "3210 env steps/s"),
            "progress: 27/108 units, 3210 env steps/s, ETA 90 s"
        );
    }

    #[test]
    fn rates_read_in_millions_or_in_steps() {
        assert_eq!(rate_text(21.34e6), "21.3 M env steps/s");
        assert_eq!(rate_text(1e5), "0.1 M env steps/s");
        assert_eq!(rate_text(3210.4), "3210 env steps/s");
    }
}
