//! Peer lists kept on disk between runs, so that the exact peer search, the slow part of a PIC
//! run on a large dataset, is done once per dataset and not once per run.
//!
//! A cache is a directory of files `peers-<fingerprint>-k<K>.bin`, each the bytes of one
//! [`PeerLists`]. The fingerprint is a 64-bit FNV-1a hash of the search keys (their width, their
//! count and every value's bits), so it changes with the dataset and with the peer metric, and
//! not with the seed, the actions or the candidate cap, which the search does not read. A run
//! with K peers reads the file of the smallest K' ≥ K, whose lists begin with its K peers. A file
//! that cannot be read back is searched again and replaced, and new files appear under their
//! name only once complete, so runs started together may share a cache.

use std::fs;
use std::path::{Path, PathBuf};

use super::RunError;
use crate::peers::PeerLists;

/// The peer lists of `keys` (`key_dim` values a row) with at least `k` peers a state: read from
/// `cache` when it holds them, otherwise searched (`progress` hears of the search alone) and,
/// when there is a cache, written to it.
pub(crate) fn peer_lists(
    cache: Option<&Path>,
    keys: &[f32],
    key_dim: usize,
    k: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<PeerLists, RunError> {
    let Some(dir) = cache else {
        return Ok(PeerLists::search(keys, key_dim, k, progress)?);
    };
    let fingerprint = fingerprint(keys, key_dim);
    for (_, path) in cached_files(dir, fingerprint, k)? {
        let Ok(bytes) = fs::read(&path) else {
            continue;
        };
        if let Ok(lists) = PeerLists::from_bytes(&bytes) {
            return Ok(lists);
        }
    }
    let lists = PeerLists::search(keys, key_dim, k, progress)?;
    fs::create_dir_all(dir).map_err(|e| RunError::io(dir, e))?;
    let path = dir.join(file_name(fingerprint, k));
    // Runs of one sweep share a process and may miss the cache at the same moment: each writes
    // its own partial file, and the last rename leaves the same lists in place.
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let write = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let partial = dir.join(format!(
        "{}.{}-{write}.partial",
        file_name(fingerprint, k),
        std::process::id()
    ));
    fs::write(&partial, lists.to_bytes()).map_err(|e| RunError::io(&partial, e))?;
    fs::rename(&partial, &path).map_err(|e| RunError::io(&path, e))?;
    Ok(lists)
}

fn file_name(fingerprint: u64, k: usize) -> String {
    format!("peers-{fingerprint:016x}-k{k}.bin")
}

/// The cache's files for `fingerprint` with K' ≥ `k`, smallest K' first.
fn cached_files(dir: &Path, fingerprint: u64, k: usize) -> Result<Vec<(usize, PathBuf)>, RunError> {
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(RunError::io(dir, e)),
    };
    let prefix = format!("peers-{fingerprint:016x}-k");
    let mut files: Vec<(usize, PathBuf)> = entries
        .filter_map(Result::ok)
        .filter_map(|entry| {
            let name = entry.file_name().into_string().ok()?;
            let cached_k: usize = name
                .strip_prefix(&prefix)?
                .strip_suffix(".bin")?
                .parse()
                .ok()?;
            (cached_k >= k).then(|| (cached_k, entry.path()))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// 64-bit FNV-1a over the width, the row count and the values' bits, all little-endian.
fn fingerprint(keys: &[f32], key_dim: usize) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let header = [key_dim as u64, (keys.len() / key_dim.max(1)) as u64];
    header
        .iter()
        .flat_map(|word| word.to_le_bytes())
        .chain(keys.iter().flat_map(|value| value.to_bits().to_le_bytes()))
        .fold(OFFSET, |hash, byte| {
            (hash ^ u64::from(byte)).wrapping_mul(PRIME)
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn keys() -> Vec<f32> {
        (0..40).map(|i| ((i * 7) % 13) as f32 * 0.5).collect()
    }

    /// The lists for `keys` with `k` peers from `dir`, and whether a search made them.
    fn lists(dir: &Path, keys: &[f32], k: usize) -> (PeerLists, bool) {
        let searched_rows = AtomicUsize::new(0);
        let progress = |rows: usize| {
            searched_rows.fetch_add(rows, Ordering::Relaxed);
        };
        let lists = peer_lists(Some(dir), keys, 2, k, &progress).unwrap();
        (lists, searched_rows.into_inner() > 0)
    }

    #[test]
    fn a_second_run_reads_the_lists_the_first_one_searched() {
        let dir = tempfile::tempdir().unwrap();
        let keys = keys();
        let (searched, was_searched) = lists(dir.path(), &keys, 3);
        assert!(was_searched);
        assert_eq!(lists(dir.path(), &keys, 3), (searched.clone(), false));
        assert_eq!(searched, PeerLists::search(&keys, 2, 3, &|_| {}).unwrap());
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|entry| entry.unwrap().file_name())
            .collect();
        assert_eq!(
            names,
            [file_name(fingerprint(&keys, 2), 3).as_str()],
            "only the finished file stays"
        );
    }

    #[test]
    fn lists_with_more_peers_serve_a_smaller_k_and_other_keys_get_their_own() {
        let dir = tempfile::tempdir().unwrap();
        let keys = keys();
        lists(dir.path(), &keys, 5);
        let (five, was_searched) = lists(dir.path(), &keys, 3);
        assert!(!was_searched);
        assert_eq!(five.k(), 5);

        let mut other = keys.clone();
        other[7] += 1.0;
        assert!(
            lists(dir.path(), &other, 3).1,
            "changed keys must not read another dataset's lists"
        );
        assert!(
            lists(dir.path(), &keys, 6).1,
            "lists of 5 peers cannot serve K = 6"
        );
    }

    #[test]
    fn runs_that_miss_the_cache_at_once_each_get_their_lists() {
        let dir = tempfile::tempdir().unwrap();
        let keys = keys();
        let expected = PeerLists::search(&keys, 2, 3, &|_| {}).unwrap();
        std::thread::scope(|scope| {
            let runs: Vec<_> = (0..8)
                .map(|_| scope.spawn(|| peer_lists(Some(dir.path()), &keys, 2, 3, &|_| {})))
                .collect();
            for run in runs {
                assert_eq!(run.join().unwrap().unwrap(), expected);
            }
        });
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|entry| entry.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn a_damaged_file_is_searched_again_and_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let keys = keys();
        let (searched, _) = lists(dir.path(), &keys, 3);
        let path = dir.path().join(file_name(fingerprint(&keys, 2), 3));
        fs::write(&path, b"not peer lists").unwrap();
        assert_eq!(lists(dir.path(), &keys, 3), (searched.clone(), true));
        assert_eq!(
            PeerLists::from_bytes(&fs::read(&path).unwrap()).unwrap(),
            searched
        );
    }

    #[test]
    fn the_fingerprint_tells_apart_widths_and_values() {
        let keys = keys();
        let base = fingerprint(&keys, 2);
        assert_eq!(base, fingerprint(&keys.clone(), 2));
        assert_ne!(base, fingerprint(&keys, 4));
        let mut negative_zero = keys.clone();
        negative_zero[0] = -0.0;
        assert_ne!(base, fingerprint(&negative_zero, 2));
    }
}
