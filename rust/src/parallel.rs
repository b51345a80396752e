//! The thread pools of the parallel paths (batches, many closed loops).

use crate::error::{Error, Result};

/// Runs `f` on a pool of `threads` threads (`None`: rayon's global pool, every core).
/// Pools are built once per thread count and reused (building one costs ~0.2 ms).
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    match threads {
        None => Ok(f()),
        Some(0) => Err(Error::invalid("threads", 0, "None or an integer >= 1")),
        Some(k) if k > 4096 => Err(Error::invalid("threads", k, "at most 4096")),
        Some(k) => {
            let pool = {
                let mut pools = POOLS.get_or_init(|| Mutex::new(HashMap::new())).lock().unwrap_or_else(|e| e.into_inner());
                match pools.get(&k) {
                    Some(p) => p.clone(),
                    None => {
                        let p = rayon::ThreadPoolBuilder::new()
                            .num_threads(k)
                            .build()
                            .map_err(|e| Error::invalid("threads", k, format!("a thread count the system allows ({e})")))?;
                        let p = Arc::new(p);
                        pools.insert(k, p.clone());
                        p
                    }
                }
            };
            Ok(pool.install(f))
        }
    }
}
