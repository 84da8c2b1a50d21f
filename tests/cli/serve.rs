//! `settle serve`: the live dashboard. Its guards over plain HTTP (a token checked on
//! every request, a non-loopback bind refused without one, a foreign Host refused, SQL in
//! a URL harmless, nothing written), then in a real browser (headless Chromium over
//! WebDriver) while a worker runs the campaign: the count and the phase diagram change
//! without a reload, a job page's figures load, the pages of the job table follow. And
//! provenance (the same issue): what each attempt records, `settle verify`, and the
//! RO-Crate export read back by ro-crate-py.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::{db_arg, query, settle, stderr, write};

const SIX: &str = r#"
name = "live"
[base.sheet]
n = 5
[base.wall]
d0 = 1.5
[axes]
e_g = [2.0, 8.0, 40.0]
alpha_deg = [0.0, 30.0]
[run]
t_end = 20.0
sample_dt = 0.5
integrator = "rkc"
tol = 1e-4
snapshot_dt = 5.0
"#;

/// A running `settle serve` (killed when dropped) and the port it printed.
pub(super) struct Server(Child, pub(super) u16);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(super) fn serve(db: &str, extra: &[&str]) -> Server {
    let mut child = Command::new(env!("CARGO_BIN_EXE_settle"))
        .args(["serve", "--db", db, "--bind", "127.0.0.1:0", "--poll-s", "0.2"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut seen = Vec::new();
    let start = Instant::now();
    let mut byte = [0u8; 1];
    while !seen.ends_with(b"\n") {
        assert!(start.elapsed() < Duration::from_secs(30), "settle serve printed no address");
        if out.read(&mut byte).unwrap() == 0 {
            let mut err = String::new();
            child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            panic!("settle serve ended: {err}");
        }
        seen.push(byte[0]);
    }
    let line = String::from_utf8(seen).unwrap();
    let port = line.split("127.0.0.1:").nth(1).unwrap().split('/').next().unwrap().parse().unwrap();
    Server(child, port)
}

/// One GET over plain HTTP/1.1: (status, headers and body as text).
pub(super) fn get(port: u16, path: &str, headers: &[&str]) -> (u16, String) {
    request(port, &format!("GET {path} HTTP/1.1"), headers)
}

fn request(port: u16, line: &str, headers: &[&str]) -> (u16, String) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut req = format!("{line}\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n");
    for h in headers {
        req.push_str(h);
        req.push_str("\r\n");
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let status = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, text)
}

fn worked(dir: &Path) -> String {
    let file = write(dir, "six.toml", SIX);
    let db = db_arg(dir, "s.db");
    let o = settle(&["run", &file, "--db", &db, "--progress", "never"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    db
}

#[test]
fn a_non_loopback_bind_needs_a_token_and_a_token_is_checked_on_every_request() {
    let dir = tempfile::tempdir().unwrap();
    let db = worked(dir.path());
    // refused before it listens: nothing is sent anywhere
    let o = settle(&["serve", "--db", &db, "--bind", "0.0.0.0:0"], None);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("needs a token"), "{}", stderr(&o));
    let o = settle(&["serve", "--db", &db, "--token", "short"], None);
    assert!(stderr(&o).contains("at least 16"), "{}", stderr(&o));
    let token = "0123456789abcdef0123";
    let file = write(dir.path(), "token", &format!("{token}\n"));
    let server = serve(&db, &["--token-file", &file]);
    let p = server.1;
    for path in ["/", "/campaigns/1", "/jobs/1", "/events", "/live.js", "/nowhere"] {
        assert_eq!(get(p, path, &[]).0, 401, "{path} without a token");
        assert_eq!(
            get(p, path, &["Authorization: Bearer 0123456789abcdef0124"]).0,
            401,
            "{path}, wrong token"
        );
        assert_eq!(get(p, &format!("{path}?token=0123456789abcdef012"), &[]).0, 401, "{path}, a prefix");
    }
    let (code, text) = get(p, "/", &[&format!("Authorization: Bearer {token}")]);
    assert_eq!(code, 200, "{text}");
    assert!(text.contains("<a href=\"/campaigns/1\">live</a>"), "{text}");
    // the token once in the URL: the answer sets the cookie, and the cookie alone is enough
    let (code, text) = get(p, &format!("/campaigns/1?token={token}"), &[]);
    assert_eq!(code, 200);
    assert!(text.contains(&format!("settle_token={token}; HttpOnly; SameSite=Strict")), "{text}");
    assert_eq!(get(p, "/jobs/2", &[&format!("Cookie: a=b; settle_token={token}")]).0, 200);
    assert_eq!(get(p, "/jobs/2", &["Cookie: settle_token=0123456789abcdef0124"]).0, 401);
}

#[test]
fn urls_with_sql_in_them_are_harmless_and_the_store_is_never_written() {
    let dir = tempfile::tempdir().unwrap();
    let db = worked(dir.path());
    let before = std::fs::read(&db).unwrap();
    let server = serve(&db, &[]);
    let p = server.1;
    assert_eq!(get(p, "/campaigns/1", &[]).0, 200);
    assert_eq!(get(p, "/campaigns/1?page=1&order=worst", &[]).0, 200);
    for (path, code) in [
        ("/campaigns/1%27%3BDROP%20TABLE%20jobs%3B--", 400),
        ("/jobs/1%20OR%201=1", 400),
        ("/jobs/-1", 404),
        ("/jobs/99999999999", 404),
        ("/campaigns/1?order=seq%3BDELETE%20FROM%20jobs", 400),
        ("/campaigns/1?order=m.seq", 400),
        ("/campaigns/1?page=-3", 400),
        ("/campaigns/1?page=1%20OR%201=1", 400),
        ("/campaigns/1?sql=SELECT%201", 400),
        ("/campaigns/7", 404),
    ] {
        let (got, text) = get(p, path, &[]);
        assert_eq!(got, code, "{path}: {text}");
    }
    // only GET and HEAD; only this machine's loopback names without a token
    assert_eq!(request(p, "POST /campaigns/1 HTTP/1.1", &["Content-Length: 0"]).0, 405);
    assert_eq!(request(p, "DELETE /jobs/1 HTTP/1.1", &[]).0, 405);
    let mut s = TcpStream::connect(("127.0.0.1", p)).unwrap();
    s.write_all(b"GET / HTTP/1.1\r\nHost: attacker.example\r\nConnection: close\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 403"), "{text}");
    drop(server);
    assert_eq!(query(&db, "SELECT COUNT(*) FROM jobs"), "COUNT(*)\n6\n");
    assert!(std::fs::read(&db).unwrap() == before, "the store's file changed while settle serve read it");
}

const BROWSER: &str = r##"
import sys, time, subprocess
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
port, settle, db = sys.argv[1], sys.argv[2], sys.argv[3]
opts = webdriver.ChromeOptions()
for a in ("--headless", "--no-sandbox", "--disable-gpu", "--window-size=1200,900"):
    opts.add_argument(a)
drv = webdriver.Chrome(service=Service(executable_path="/usr/bin/chromedriver"), options=opts)
base = "http://127.0.0.1:" + port
def wait(what, cond, limit=120):
    end = time.time() + limit
    while time.time() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError("timed out waiting for " + what)
def labelled():
    # in one script: the live parts may be replaced between two WebDriver calls
    return drv.execute_script("return Array.from(document.querySelectorAll('rect.cell')).filter(c => c.getAttribute('data-label') !== 'none').length")
def text(css):
    return drv.execute_script("var e = document.querySelector(arguments[0]); return e ? e.textContent : ''", css)
def ids():
    return drv.execute_script("return Array.from(document.querySelectorAll('table.jobs td a')).map(a => a.textContent)")
def click(link):
    assert drv.execute_script("var a = Array.from(document.querySelectorAll('a')).find(a => a.textContent === arguments[0]); if (a) a.click(); return !!a", link), link
try:
    drv.get(base + "/campaigns/1")
    assert text(".labelled") == "0 labelled", text(".labelled")
    assert labelled() == 0
    drv.execute_script("window.notReloaded = 1")
    worker = subprocess.Popen([settle, "work", "--db", db, "--workers", "1", "--progress", "never"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # the count and the diagram change while the worker runs, without a reload
    wait("a job done on the page", lambda: text(".state-done") != "")
    wait("a labelled cell", lambda: labelled() > 0)
    first = labelled()
    assert drv.execute_script("return window.notReloaded") == 1, "the page was reloaded"
    assert drv.execute_script("return window.settleUpdates || 0") >= 1
    worker.wait(timeout=300)
    assert worker.returncode == 0, worker.stderr.read()
    wait("every cell labelled", lambda: labelled() == 6)
    assert drv.execute_script("return window.notReloaded") == 1, "the page was reloaded"
    assert text(".labelled") == "6 labelled" and text(".state-done") == "done 6", (text(".labelled"), text(".state-done"))
    print("live", first, "then 6")
    # pagination: two jobs a page (settle serve --page-size 2); the live updates go on
    # replacing the page's parts, so each look and click is one script
    assert text(".pager").strip().startswith("page 1 of 3"), text(".pager")
    assert ids() == ["1", "2"], ids()
    click("next")
    wait("page 2", lambda: text(".pager .page") == "2")
    assert ids() == ["3", "4"], ids()
    # a job page's figures: three series charts and the shapes at its frames
    click("3")
    wait("job 3", lambda: text("h1") == "Job 3")
    charts = drv.find_elements(By.CSS_SELECTOR, ".shapes > svg")
    frames = drv.find_elements(By.CSS_SELECTOR, "figure.frame svg polygon, figure.frame svg path")
    assert len(charts) == 3, len(charts)
    assert len(drv.find_elements(By.CSS_SELECTOR, "figure.frame")) == 6 and len(frames) > 20, len(frames)
    size = drv.execute_script("var r = document.querySelector('figure.frame svg').getBoundingClientRect(); return [r.width, r.height]")
    assert size == [170, 140], size
    assert drv.find_element(By.CSS_SELECTOR, "b.label").text in ("escaping", "depositing", "sliding", "rolling", "trapped", "undetermined")
    print("ok")
finally:
    drv.quit()
"##;

#[test]
fn in_a_browser_the_dashboard_follows_a_running_campaign() {
    let browser = super::python_imports("selenium") && Path::new("/usr/bin/chromedriver").exists();
    if !super::required(browser, "chromium, chromium-driver and python3 with selenium") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "six.toml", &SIX.replace("t_end = 20.0", "t_end = 60.0"));
    let db = db_arg(dir.path(), "s.db");
    let o = settle(&["run", &file, "--db", &db, "--submit-only"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let server = serve(&db, &["--page-size", "2"]);
    let script = write(dir.path(), "browser.py", BROWSER);
    let o = Command::new("python3")
        .args([&script, &server.1.to_string(), env!("CARGO_BIN_EXE_settle"), &db])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    assert!(out.contains("then 6") && out.trim_end().ends_with("ok"), "{out}");
}

#[test]
fn on_postgres_the_pages_answer_as_on_sqlite() {
    let dir = tempfile::tempdir().unwrap();
    let Some(db) = super::store_arg("postgres", dir.path(), "serve") else { return };
    let file = write(dir.path(), "six.toml", SIX);
    let o = settle(&["run", &file, "--db", &db, "--progress", "never"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let server = serve(&db, &[]);
    let (code, text) = get(server.1, "/campaigns/1", &[]);
    assert_eq!(code, 200, "{text}");
    assert_eq!(text.matches("class=\"cell\"").count(), 6, "{text}");
    assert!(text.contains("done 6") && text.contains("6 labelled"), "{text}");
    let (code, text) = get(server.1, "/jobs/6", &[]);
    assert!(
        code == 200 && text.contains("<h1>Job 6</h1>") && text.contains("figure class=\"frame\""),
        "{text}"
    );
    assert!(!text.contains("settle-test"), "a page shows the server's password");
    assert_eq!(get(server.1, "/jobs/1%3B%20DROP%20TABLE%20jobs", &[]).0, 400);
    assert_eq!(query(&db, "SELECT COUNT(*) AS n FROM jobs"), "n\n6\n");
}

/// Provenance (issue 26): each attempt records the code that ran it; `settle explain`
/// shows it; `settle verify` checks the stored rows against their checksums, reruns a job,
/// says bit-identical, and after a stored value is changed by one unit in the last place
/// names the damaged row and the value and exits 4 (issue 22, item 4).
#[test]
fn attempts_record_their_code_and_verify_reruns_a_job_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let db = worked(dir.path());
    let o = settle(&["explain", "3", "--db", &db], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let e: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &e["attempts"][0]["provenance"];
    let exe = std::fs::read(env!("CARGO_BIN_EXE_settle")).unwrap();
    assert_eq!(p["binary_sha256"].as_str().unwrap(), queue::checksum(&exe), "{p}");
    let commit = p["commit"].as_str().unwrap();
    assert!(
        commit == "unknown" || (commit.len() == 40 && commit.chars().all(|c| c.is_ascii_hexdigit())),
        "{p}"
    );
    assert!(p["dirty"].is_boolean() && p["rustc"].as_str().unwrap().starts_with("rustc "), "{p}");
    assert!(["x86_64+avx512f+avx512dq", "x86_64+avx2+fma", "aarch64+neon", "generic"]
        .contains(&p["cpu_features"].as_str().unwrap()));
    assert_eq!(p["threads"], 1);
    let o = settle(&["verify", "3", "--db", &db], None);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success()
            && out.contains("\njob 3: bit-identical (41 samples of 23 values and 25 final positions"),
        "{out}{}",
        stderr(&o)
    );
    // every stored row checked against its checksum first (41 samples, the result, its
    // checkpoints and frames), none of them stored before checksums
    assert!(out.starts_with("job 3: ") && out.contains(" stored rows match their checksums\n"), "{out}");
    assert!(!out.contains("not checked"), "{out}");
    // one value one unit in the last place off, behind settle's back
    let bumped = Command::new("python3")
        .args(["-c", "import sqlite3, struct, sys; c = sqlite3.connect(sys.argv[1]); v = c.execute('SELECT d FROM samples WHERE job_id = 3 AND idx = 10').fetchone()[0]; b = struct.unpack('<q', struct.pack('<d', v))[0] + 1; c.execute('UPDATE samples SET d = ? WHERE job_id = 3 AND idx = 10', (struct.unpack('<d', struct.pack('<q', b))[0],)); c.commit()", &db])
        .status()
        .unwrap();
    assert!(bumped.success());
    let o = settle(&["verify", "3", "--db", &db], None);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(4), "{out}{}", stderr(&o));
    assert!(
        out.contains("differs from its stored results (1 values)") && out.contains("sample 10 d: stored"),
        "{out}"
    );
    assert!(out.contains("the same provenance as this run"), "{out}");
    // and the changed row is named as damaged, not only as a value the rerun differs from
    assert!(
        out.contains("job 3: 1 stored rows do not match their checksums")
            && out.contains("  job 3 sample 10\n"),
        "{out}"
    );
    let o = settle(&["verify", "99", "--db", &db], None);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
}

const CRATE_CHECK: &str = r##"
import sys, json, hashlib, os
from rocrate.rocrate import ROCrate
d = sys.argv[1]
c = ROCrate(d)
assert c.root_dataset["name"] == "settle campaign live", c.root_dataset["name"]
parts = sorted(e.id for e in c.data_entities)
assert parts == sorted(["campaign.toml", "jobs.csv", "provenance.json", "results/finished.parquet", "results/series.parquet", "results/labels.parquet", "results/attempts.parquet"]), parts
for e in c.data_entities:
    b = open(os.path.join(d, e.id), "rb").read()
    assert e["sha256"] == hashlib.sha256(b).hexdigest() and int(e["contentSize"]) == len(b), e.id
run = c.dereference("#run")
assert run.type == "CreateAction" and len(run["instrument"]) == 1, run.type
assert run["instrument"][0]["identifier"] == sys.argv[2], run["instrument"][0]["identifier"]
prov = json.load(open(os.path.join(d, "provenance.json")))
assert len(prov) == 6 and all(p["provenance"]["binary_sha256"] == sys.argv[3] for p in prov)
print("ok", len(parts))
"##;

/// `settle export ro-crate`: read back by ro-crate-py (an independent reader), every file's
/// size and SHA-256 as its entity says, the run's instrument the commit that ran it.
#[test]
fn a_campaign_exports_as_an_ro_crate_that_ro_crate_py_reads() {
    let dir = tempfile::tempdir().unwrap();
    let db = worked(dir.path());
    let out = dir.path().join("crate");
    let o = settle(&["export", "ro-crate", "live", "--db", &db, "--out", out.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("RO-Crate: 6 jobs, 6 attempts, 1 code identities"));
    let e = settle(&["export", "ro-crate", "live", "--db", &db, "--out", out.to_str().unwrap()], None);
    assert!(!e.status.success() && stderr(&e).contains("not empty"), "{}", stderr(&e));
    if !super::required(super::python_imports("rocrate"), "python3 with rocrate (ro-crate-py)") {
        return;
    }
    let o = settle(&["explain", "1", "--db", &db], None);
    let e: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &e["attempts"][0]["provenance"];
    let script = write(dir.path(), "check.py", CRATE_CHECK);
    let o = Command::new("python3")
        .args([
            &script,
            out.to_str().unwrap(),
            p["commit"].as_str().unwrap(),
            p["binary_sha256"].as_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "ok 7");
}

/// The diagram's labels are kept between requests and only those stored since are read
/// (issue 26): a label replaced behind the server's back shows at the next request, a
/// label removed (as `settle retry` removes a rerun job's) is gone at the next request.
#[test]
fn the_diagram_follows_labels_replaced_and_removed_between_requests() {
    let dir = tempfile::tempdir().unwrap();
    let db = worked(dir.path());
    let server = serve(&db, &[]);
    let cells = |label: &str| {
        let (code, text) = get(server.1, "/campaigns/1/live", &[]);
        assert_eq!(code, 200, "{text}");
        text.matches(&format!("class=\"cell\" data-label=\"{label}\"")).count()
    };
    assert_eq!((cells("none"), cells("rolling")), (0, 0));
    let write = |sql: &str| {
        let o = Command::new("python3")
            .args(["-c", "import sqlite3, sys, time; c = sqlite3.connect(sys.argv[1]); c.execute(sys.argv[2].replace('NOW', repr(time.time()))); c.commit()", &db, sql])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    };
    write("UPDATE labels SET label = 'rolling', created_at = NOW WHERE job_id = 2");
    assert_eq!(cells("rolling"), 1, "job 2's label replaced");
    write("DELETE FROM label_values WHERE job_id = 3");
    write("DELETE FROM labels WHERE job_id = 3");
    assert_eq!(cells("none"), 1, "job 3's label removed");
    assert_eq!(cells("rolling"), 1);
}
