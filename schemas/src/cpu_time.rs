//! CPU time of this process and of its finished children, s, by
//! getrusage(2): what a run costs on a shared machine, where wall time
//! also counts the other programs' share of the cores.

fn rusage_s(who: libc::c_int) -> f64 {
    // SAFETY: getrusage(2) fills the struct it is given; all-zero is a valid rusage.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(who, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// User plus system time of every thread of this process so far, s.
pub fn own_s() -> f64 {
    rusage_s(libc::RUSAGE_SELF)
}

/// User plus system time of this process's children that have ended, s.
pub fn children_s() -> f64 {
    rusage_s(libc::RUSAGE_CHILDREN)
}

#[cfg(test)]
mod tests {
    #[test]
    fn own_time_grows_with_work_and_is_never_negative() {
        let t0 = super::own_s();
        let mut x = 0.0f64;
        let start = std::time::Instant::now();
        while start.elapsed().as_millis() < 50 {
            x = std::hint::black_box(x + 1.0);
        }
        let t1 = super::own_s();
        assert!(t0 >= 0.0 && t1 > t0, "{t0} -> {t1}");
        assert!(super::children_s() >= 0.0);
    }
}
