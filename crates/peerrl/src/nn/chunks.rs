//! Element-wise passes over long parameter vectors (Adam, Polyak averaging), split into fixed
//! chunks over rayon's threads.
//!
//! Every element is computed by the same code whichever thread runs its chunk, and no value
//! depends on another element, so the results are bit for bit those of one thread.

/// Elements per chunk handed to a thread.
pub(super) const CHUNK_LEN: usize = 1 << 14;

/// Below this many elements a pass stays on the calling thread: waking a second one costs
/// about what a pass over this many takes.
const PARALLEL_MIN_LEN: usize = 1 << 15;

/// Whether a pass over `len` elements is worth splitting over the threads of the current pool.
pub(super) fn split_over_threads(len: usize) -> bool {
    len >= PARALLEL_MIN_LEN && rayon::current_num_threads() > 1
}
