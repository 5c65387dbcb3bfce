//! A process's memory as Linux reports it (`/proc/<pid>/status`), for the benchmarks and the
//! load test; None where there is no `/proc`.

/// A `kB` field of `/proc/<pid>/status` (`VmRSS:`, `VmHWM:`, …), in bytes.
pub fn status_bytes(pid: u32, field: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with(field))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Resident memory now and at its peak (`VmRSS`, `VmHWM`), in bytes.
pub fn rss(pid: u32) -> Option<(u64, u64)> {
    Some((status_bytes(pid, "VmRSS:")?, status_bytes(pid, "VmHWM:")?))
}

#[cfg(test)]
mod tests {
    #[test]
    fn this_process_has_resident_memory() {
        if let Some((now, peak)) = super::rss(std::process::id()) {
            assert!(now > 0 && peak >= now);
        }
    }
}
