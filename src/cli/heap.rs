//! glibc's allocator on transparent huge pages, for the whole process (lavapipe and LLVM included).
//!
//! On the 2-core build machine (a virtual machine), faulting in a fresh 4 KiB page costs about
//! 4 us, and a `lampa render` of a traced scene faults in about 13,600 of them: 55 ms of a process
//! of 0.2-0.4 s. Most are lavapipe building its shaders (NIR, on the heap) and the dynamic loader
//! relocating the driver. glibc can ask for huge pages for its heaps itself (the tunable
//! `glibc.malloc.hugetlb=1`, glibc 2.35 and later: `madvise` on every heap it grows, which Linux
//! honours in its `always` and `madvise` THP modes), which leaves about 5,100 faults. A tunable is
//! read only when a program starts, so `lampa` starts itself again with it set, before it does
//! anything else; the exec costs about 2 ms.
//!
//! Whitted's and the bunny's `lampa render` processes, twelve alternating runs each with the
//! tunable at 0 and at 1, median: 0.245 -> 0.22 s and 0.395 -> 0.355 s (the README's "The whole
//! process, profiled with symbols").
//!
//! Left as they are: a `GLIBC_TUNABLES` that already names `glibc.malloc.hugetlb` (`=0` turns
//! it off, for a debugger that should not see the exec), a run through the dynamic loader (the
//! executable is then the loader), and a program that uses lampa as a library.

/// The tunable this sets.
#[cfg_attr(not(all(target_os = "linux", target_env = "gnu")), allow(dead_code))]
const TUNABLE: &str = "glibc.malloc.hugetlb";

/// `GLIBC_TUNABLES` with `glibc.malloc.hugetlb=1` added after what it holds, or `None` where it
/// names that tunable already (the exec has been done, or the user chose a value).
#[cfg_attr(not(all(target_os = "linux", target_env = "gnu")), allow(dead_code))]
fn with_huge_pages(tunables: &std::ffi::OsStr) -> Option<std::ffi::OsString> {
    if tunables.to_string_lossy().contains(TUNABLE) {
        return None;
    }
    let mut value = tunables.to_os_string();
    if !value.is_empty() {
        value.push(":");
    }
    value.push(format!("{TUNABLE}=1"));
    Some(value)
}

/// Execs this program again with `glibc.malloc.hugetlb=1` added to `GLIBC_TUNABLES`, unless the
/// variable names that tunable already. Returns only when no exec happened, or it failed: lampa
/// then runs on ordinary pages, as correctly.
pub fn on_huge_pages() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::os::unix::process::CommandExt as _;
        let tunables = std::env::var_os("GLIBC_TUNABLES").unwrap_or_default();
        let Some(value) = with_huge_pages(&tunables) else {
            return;
        };
        // Run through the dynamic loader (`ld-linux-x86-64.so.2 lampa ...`), the executable is
        // the loader, and starting it again with lampa's arguments would not start lampa.
        let exe = std::fs::read_link("/proc/self/exe").unwrap_or_default();
        if exe
            .file_name()
            .is_none_or(|name| name.to_string_lossy().starts_with("ld-"))
        {
            return;
        }
        let mut args = std::env::args_os();
        let Some(arg0) = args.next() else {
            return;
        };
        // The same executable, arguments, descriptors and process; `exec` returns only on
        // failure (no /proc, say), and then the run goes on here.
        let _ = std::process::Command::new("/proc/self/exe")
            .arg0(arg0)
            .args(args)
            .env("GLIBC_TUNABLES", value)
            .exec();
    }
}

#[cfg(test)]
mod tests {
    use super::with_huge_pages;
    use std::ffi::OsStr;

    #[test]
    fn the_tunable_is_added_once_and_a_users_choice_kept() {
        assert_eq!(
            with_huge_pages(OsStr::new("")).unwrap(),
            "glibc.malloc.hugetlb=1"
        );
        assert_eq!(
            with_huge_pages(OsStr::new("glibc.malloc.trim_threshold=1")).unwrap(),
            "glibc.malloc.trim_threshold=1:glibc.malloc.hugetlb=1"
        );
        // After the exec, and where the user turned it off.
        assert_eq!(with_huge_pages(OsStr::new("glibc.malloc.hugetlb=1")), None);
        assert_eq!(
            with_huge_pages(OsStr::new("x=1:glibc.malloc.hugetlb=0")),
            None
        );
    }
}
