//! Same-host crash recovery without waiting for the lease. A worker killed with SIGKILL
//! (or by the out-of-memory killer) holds its jobs until their leases run out, 30 s by
//! default. A worker on the same host can tell at once that the holder is gone: no process
//! has the holder's pid, or the process that has it started after the attempt did (the pid
//! was reused). It then ends the lease, and the ordinary claim takes the job back, as it
//! takes any expired lease (fenced by the token; the attempt lost, not counted if it had
//! made progress). Never across hosts: another host's processes cannot be seen from here.
//! Only on Linux (it reads /proc); elsewhere leases expire as before.

use queue::Store;

use crate::error::RunnerError;
use crate::events::{Event, Events};

/// Clock ticks per second of /proc's start times (USER_HZ, 100 on Linux).
const TICKS_PER_S: f64 = 100.0;

/// The start time of process `pid` in seconds since the Unix epoch, from /proc: `Ok(None)`
/// when no such process exists, `Err(())` when /proc cannot tell.
fn started(pid: i64) -> Result<Option<f64>, ()> {
    let stat = match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(_) => return Err(()),
    };
    // the fields after the command name, which is in parentheses and may hold spaces;
    // starttime is field 22 of the whole line, the 20th after the name
    let rest = stat.rsplit_once(')').ok_or(())?.1;
    let ticks: f64 = rest.split_whitespace().nth(19).and_then(|v| v.parse().ok()).ok_or(())?;
    let boot: f64 = std::fs::read_to_string("/proc/stat")
        .map_err(|_| ())?
        .lines()
        .find_map(|l| l.strip_prefix("btime ").and_then(|v| v.trim().parse().ok()))
        .ok_or(())?;
    Ok(Some(boot + ticks / TICKS_PER_S))
}

/// Whether the process `pid` that started an attempt at `attempt_started` (epoch seconds)
/// is certainly gone: no such process, or one that started more than 2 s after the
/// attempt (the pid reused). Anything uncertain counts as alive.
pub fn gone(pid: i64, attempt_started: f64) -> bool {
    if !std::path::Path::new("/proc/self/stat").exists() || pid <= 0 {
        return false;
    }
    // the tick rate is assumed (USER_HZ = 100): were it higher, start times would come
    // out too late and a live holder could look younger than its attempt. This process's
    // own start time would then lie in the future; then nothing counts as gone.
    let now =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    match started(i64::from(std::process::id())) {
        Ok(Some(own)) if own <= now + 1.0 => {}
        _ => return false,
    }
    match started(pid) {
        Ok(None) => true,
        Ok(Some(t)) => t > attempt_started + 2.0,
        Err(()) => false,
    }
}

/// Ends the leases of this host's jobs whose holder process is gone; returns how many.
pub async fn reclaim_local(
    store: &Store,
    host: &str,
    me: u32,
    now: f64,
    events: &dyn Events,
) -> Result<usize, RunnerError> {
    let mut n = 0;
    let running = store.running_on_host(host).await?;
    if running.is_empty() {
        return Ok(0);
    }
    // attempts' start times are the store's clock (the server's, on PostgreSQL); /proc's
    // are this host's: compare them on this host's clock
    let skew = store.clock(now).await? - now;
    for (job, token, pid, started_at) in running {
        if pid == i64::from(me) || !gone(pid, started_at - skew) {
            continue;
        }
        if store.expire_lease(job, token, now).await? {
            events.on(&Event::HolderGone { job, pid });
            n += 1;
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    #[test]
    fn a_live_process_is_not_gone_and_a_dead_or_reused_pid_is() {
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
        let me = i64::from(std::process::id());
        // this process started before now: alive for an attempt started now
        assert!(!gone(me, now));
        // an attempt that started long before this process did: its pid was reused
        assert!(gone(me, now - 1e6));
        // a pid past the kernel's limit exists nowhere
        assert!(gone(i64::from(i32::MAX), now));
        let t = started(me).unwrap().unwrap();
        assert!(t <= now + 1.0 && t > now - 86_400.0 * 365.0, "start time {t} against now {now}");
    }
}
