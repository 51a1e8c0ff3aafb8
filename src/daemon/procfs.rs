//! A process's CPU time and peak memory from Linux's `/proc` (for the demo's report, the mock's
//! summary, the benchmarks and the tests; `None` where `/proc` is not there or unreadable), and
//! the daemon's own user id (the files it trusts are its user's).

/// The daemon's effective user id (the owner of `/proc/self`).
///
/// # Errors
/// `/proc/self` unreadable.
pub fn own_uid() -> std::io::Result<u32> {
    use std::os::unix::fs::MetadataExt;
    Ok(std::fs::metadata("/proc/self")?.uid())
}

/// User + system CPU seconds of process `pid` (`None`: this process) so far: fields 14 and 15 of
/// `/proc/PID/stat`, read after the command name's closing parenthesis (a name may hold spaces
/// and parentheses), at USER_HZ = 100 ticks per second (Linux's fixed value for this file).
pub fn cpu_seconds(pid: Option<u32>) -> Option<f64> {
    let path = pid.map_or_else(|| "/proc/self/stat".to_string(), |p| format!("/proc/{p}/stat"));
    let stat = std::fs::read_to_string(path).ok()?;
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Peak resident memory of process `pid` (`None`: this process), MB: `VmHWM` of `/proc/PID/status`.
pub fn peak_rss_mb(pid: Option<u32>) -> Option<f64> {
    let path = pid.map_or_else(|| "/proc/self/status".to_string(), |p| format!("/proc/{p}/status"));
    let status = std::fs::read_to_string(path).ok()?;
    let kb: f64 = status.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_has_used_some_cpu_and_memory() {
        let t0 = cpu_seconds(None).expect("/proc/self/stat");
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        std::hint::black_box(x);
        assert!(cpu_seconds(None).unwrap() >= t0);
        assert!(cpu_seconds(Some(std::process::id())).is_some());
        assert!(peak_rss_mb(None).is_some_and(|m| m > 0.5));
        assert_eq!(cpu_seconds(Some(u32::MAX)), None, "no such process");
    }
}
