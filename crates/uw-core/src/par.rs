//! The one thread pool for CPU work: rayon's global pool, shared by every stage, so that a
//! server reconstructing several pairs at once does not start threads per call or oversubscribe
//! the cores (set `RAYON_NUM_THREADS` to limit it).
//!
//! Everything here is deterministic: each output element depends only on its own index, never
//! on how the work was split, so results do not depend on the number of threads.

use rayon::prelude::*;

pub use rayon::join;

/// Runs `f(row_index, row)` over the rows (`row_len` elements each; the last may be shorter) of
/// a row-major buffer on the pool.
pub fn par_rows<T: Send>(buf: &mut [T], row_len: usize, f: impl Fn(usize, &mut [T]) + Sync + Send) {
    if buf.is_empty() {
        return;
    }
    buf.par_chunks_mut(row_len.max(1)).enumerate().for_each(|(y, row)| f(y, row));
}

/// [`par_rows`] over two buffers of the same shape at once: `f(row_index, row_a, row_b)`.
pub fn par_rows2<A: Send, B: Send>(
    a: &mut [A],
    b: &mut [B],
    row_len: usize,
    f: impl Fn(usize, &mut [A], &mut [B]) + Sync + Send,
) {
    let n = row_len.max(1);
    a.par_chunks_mut(n).zip(b.par_chunks_mut(n)).enumerate().for_each(|(y, (ra, rb))| f(y, ra, rb));
}

/// `f` of every item, in order, on the pool (each value depends on its item only).
pub fn par_map<T: Sync, U: Send>(items: &[T], f: impl Fn(&T) -> U + Sync + Send) -> Vec<U> {
    items.par_iter().map(f).collect()
}

/// Threads of the pool (what "all cores" means here).
pub fn threads() -> usize {
    rayon::current_num_threads()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every row is visited once with its own index, also for a short last row and an empty
    /// buffer; the map keeps order.
    #[test]
    fn rows_are_visited_once_with_their_index() {
        let mut buf = vec![0usize; 10 * 7 + 3];
        par_rows(&mut buf, 10, |y, row| row.iter_mut().for_each(|v| *v += y + 1));
        for (i, v) in buf.iter().enumerate() {
            assert_eq!(*v, i / 10 + 1, "element {i}");
        }
        par_rows(&mut Vec::<u8>::new(), 4, |_, _| panic!("no rows"));
        assert_eq!(par_map(&[1, 2, 3], |x| x * 2), vec![2, 4, 6]);
        assert!(threads() >= 1);
    }
}
