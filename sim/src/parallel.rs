//! Independent runs spread over the cores: each of a list of seeds run once, a few workers at a
//! time, each worker with an environment of its own, the results in seed order. When a seed's
//! run does not depend on the runs before it, the results are those of one worker, bit for bit
//! (learning seeds, the fresh episodes that judge a schema, the reach oracle's placements).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The number of runs at once by default: one per core.
pub fn workers() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

/// Runs `run` on each of `seeds`, `workers` at a time (at least one), each worker on an
/// environment `make` gives it when it takes its first seed. Returns the results in seed order,
/// or the error of the first seed, in that order, whose run (or environment) failed. A failure
/// lets the runs in progress finish and starts no more; every seed before the failed one has
/// run then, as in a serial run.
pub fn over<W, T: Send, E: Send>(
    seeds: &[u64],
    workers: usize,
    make: &(dyn Fn() -> Result<W, E> + Sync),
    run: &(dyn Fn(&mut W, u64) -> Result<T, E> + Sync),
) -> Result<Vec<T>, E> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let mut done: Vec<(usize, Result<T, E>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers.clamp(1, seeds.len().max(1)))
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    let mut env = None;
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        if i >= seeds.len() || failed.load(Ordering::SeqCst) {
                            return out;
                        }
                        let w = match &mut env {
                            Some(w) => w,
                            None => match make() {
                                Ok(w) => env.insert(w),
                                Err(e) => {
                                    failed.store(true, Ordering::SeqCst);
                                    out.push((i, Err(e)));
                                    return out;
                                }
                            },
                        };
                        let result = run(w, seeds[i]);
                        if result.is_err() {
                            failed.store(true, Ordering::SeqCst);
                        }
                        out.push((i, result));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a run does not panic"))
            .collect()
    });
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// In seed order whatever the number of workers; the first error in seed order, with every
    /// seed before it run.
    #[test]
    fn runs_come_back_in_seed_order_and_the_first_error_wins() {
        let seeds: Vec<u64> = (0..40).collect();
        let square = |_: &mut (), s: u64| Ok::<u64, String>(s * s);
        let serial = over(&seeds, 1, &|| Ok(()), &square).unwrap();
        for workers in [2, 3, 8, 100] {
            assert_eq!(over(&seeds, workers, &|| Ok(()), &square).unwrap(), serial);
        }
        assert_eq!(
            over(&[], 4, &|| Ok(()), &square).unwrap(),
            Vec::<u64>::new()
        );
        let ran = std::sync::Mutex::new(Vec::new());
        let failing = |_: &mut (), s: u64| {
            ran.lock().unwrap().push(s);
            if s == 7 || s == 9 {
                Err(format!("seed {s}"))
            } else {
                Ok(s)
            }
        };
        for workers in [1, 2, 4] {
            ran.lock().unwrap().clear();
            assert_eq!(
                over(&seeds, workers, &|| Ok(()), &failing),
                Err("seed 7".into())
            );
            let ran = ran.lock().unwrap();
            assert!((0..7).all(|s| ran.contains(&s)), "{ran:?}");
        }
        let no_env = over(
            &seeds,
            2,
            &|| Err::<(), _>("no robot".to_string()),
            &|_, s| Ok(s),
        );
        assert_eq!(no_env, Err("no robot".to_string()));
    }
}
