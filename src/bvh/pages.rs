//! Large build arrays on transparent huge pages. A first touch of a fresh 4 KiB page costs about
//! 4 us on the 2-core build machine (a virtual machine: 31 ms to fault in 32 MiB, against 5.5 ms
//! on 2 MiB pages), and a 1M-triangle build writes about 260 MiB of fresh arrays, so the page
//! faults had been most of its time. Linux gives huge pages to a range that asks for them
//! (`madvise`) in its `always` and `madvise` modes (this machine's is `madvise`); elsewhere this
//! is a no-op.

/// Arrays smaller than this keep the allocator's pages: a huge page is 2 MiB.
const MIN_BYTES: usize = 8 << 20;

/// An empty vector with room for `len` elements whose whole 2 MiB pages are on huge pages where
/// the system gives them.
pub fn with_capacity<T>(len: usize) -> Vec<T> {
    let v = Vec::with_capacity(len);
    advise(&v);
    v
}

/// `len` zeroed elements: the allocator's fresh zero pages (not yet touched), advised as above.
pub fn zeroed<T: bytemuck::Zeroable>(len: usize) -> Vec<T> {
    let v = bytemuck::zeroed_vec(len);
    advise(&v);
    v
}

/// Asks for huge pages over the whole 2 MiB pages inside `v`'s allocation. Only a hint: pages
/// already touched stay as they are, and the contents never change.
fn advise<T>(v: &Vec<T>) {
    let bytes = v.capacity() * std::mem::size_of::<T>();
    if bytes < MIN_BYTES {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = (v.as_ptr() as usize).next_multiple_of(HUGE);
        let end = (v.as_ptr() as usize + bytes) & !(HUGE - 1);
        if end > start {
            // SAFETY: the range lies inside the vector's allocation; MADV_HUGEPAGE changes how
            // the kernel backs the pages, never what they hold. A refusal (no THP) is harmless.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn advised_vectors_are_ordinary_vectors() {
        let mut v: Vec<u64> = super::with_capacity(2 << 20);
        v.extend(0..(2u64 << 20));
        assert_eq!(v.iter().sum::<u64>(), (2u64 << 20) * ((2u64 << 20) - 1) / 2);
        let z: Vec<[f32; 4]> = super::zeroed(1 << 20);
        assert!(z.iter().all(|x| *x == [0.0; 4]));
    }
}
