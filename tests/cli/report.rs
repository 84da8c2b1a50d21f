//! `settle report`: one offline HTML file, checked as text and then in a real browser
//! (headless Chromium driven over WebDriver by chromium-driver and Python's selenium):
//! a screenshot that is not blank, the phase table there, and a link from a table cell that
//! takes the browser to its job's section.

use super::{db_arg, settle, stderr, write};

const TWO: &str = r#"
name = "rep"
description = "two stiffnesses beside two walls"
[base.sheet]
n = 5
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 8.0]
alpha_deg = [0.0, 60.0]
[run]
t_end = 20.0
sample_dt = 1.0
integrator = "rkc"
tol = 1e-4
snapshot_dt = 5.0
"#;

const BROWSER: &str = r##"
import sys, io, sqlite3
from PIL import Image
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
path, shot, db = sys.argv[1], sys.argv[2], sys.argv[3]
stored = sorted(r[0] for r in sqlite3.connect(db).execute("SELECT label FROM labels"))
assert len(stored) == 4, stored
opts = webdriver.ChromeOptions()
for a in ("--headless", "--no-sandbox", "--disable-gpu", "--window-size=1200,900", "--hide-scrollbars"):
    opts.add_argument(a)
drv = webdriver.Chrome(service=Service(executable_path="/usr/bin/chromedriver"), options=opts)
try:
    drv.get("file://" + path)
    png = drv.get_screenshot_as_png()
    open(shot, "wb").write(png)
    img = Image.open(io.BytesIO(png)).convert("RGB")
    colours = img.getcolors(maxcolors=1 << 24)
    white = sum(n for n, c in colours if c == (255, 255, 255))
    ink = 1 - white / (img.width * img.height)
    assert len(colours) > 50 and ink > 0.03, ("blank screenshot", len(colours), ink)
    assert drv.title == "settle report: rep", drv.title
    rows = drv.find_elements(By.CSS_SELECTOR, "table.phase tr")
    assert len(rows) == 3, len(rows)  # the head and one row per E_G
    cells = drv.find_elements(By.CSS_SELECTOR, "table.phase a.label")
    assert sorted(c.text for c in cells) == stored, ([c.text for c in cells], stored)
    # follow the last cell's link: the browser goes to that job's section and shows it
    link = cells[-1]
    target = link.get_attribute("href").split("#")[1]
    drv.execute_script("arguments[0].click();", link)
    assert drv.execute_script("return location.hash") == "#" + target
    top = drv.execute_script("return document.getElementById(arguments[0]).getBoundingClientRect().top", target)
    assert -2 <= top <= 60, ("the section is not at the top of the view", top)
    sec = drv.find_element(By.ID, target)
    assert sec.value_of_css_property("background-color") == "rgba(255, 243, 176, 1)", sec.value_of_css_property("background-color")
    assert sec.find_element(By.TAG_NAME, "h3").text.startswith("Job " + target.split("-")[1] + ":")
    after = Image.open(io.BytesIO(drv.get_screenshot_as_png())).convert("RGB")
    band = [after.getpixel((x, y)) for x in range(0, after.width, 7) for y in range(0, 80, 3)]
    assert sum(1 for p in band if p == (255, 243, 176)) > 20, "the highlighted section is not on screen"
    shapes = sec.find_elements(By.CSS_SELECTOR, "img.shape")
    assert len(shapes) == 5 and all(s.get_property("naturalWidth") == 170 for s in shapes), len(shapes)
    assert drv.execute_script("return document.images.length") > 0
    print("ok", target)
finally:
    drv.quit()
"##;

#[test]
fn the_report_opens_in_a_browser_and_its_table_links_to_each_run() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "rep.toml", TWO);
    let db = db_arg(dir.path(), "r.db");
    let figs = dir.path().join("figures");
    // a campaign not yet worked: a report marked partial, not an error
    let o = settle(&["run", &file, "--db", &db, "--submit-only"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let early = dir.path().join("early.html");
    let o = settle(&["report", "rep", "--db", &db, "--out", early.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&early).unwrap();
    assert!(text.contains("class=\"partial\"") && text.contains("Partial: 0 of 4 jobs finished"));
    assert!(text.contains("CPU used: 0.000 CPU-hours in 0 attempts") && !text.contains("-0.000"), "{text}");
    // the whole campaign: `settle run` writes the report and says where
    let o = settle(&["run", &file, "--db", &db, "--figures", figs.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let html = figs.join("rep/report.html");
    assert!(out.contains(&format!("report: {} (4 jobs, 4 finished, 4 labelled)", html.display())), "{out}");
    let text = std::fs::read_to_string(&html).unwrap();
    assert!(!text.contains("class=\"partial\""));
    // self-contained: nothing fetched from anywhere
    for bad in ["src=\"http", "href=\"http", "<script", "@import", "url("] {
        assert!(!text.contains(bad), "the report refers outside itself: {bad}");
    }
    // every link of the table has its section, and every job a section with its attempts
    for id in 1..=4 {
        assert!(
            text.contains(&format!("href=\"#job-{id}\"")) && text.contains(&format!("id=\"job-{id}\"")),
            "{id}"
        );
    }
    assert_eq!(text.matches("<section class=\"job\"").count(), 4);
    assert_eq!(text.matches("<img class=\"shape\"").count(), 20, "five shapes for each of the four jobs");
    assert!(text.contains("Nothing remains") && text.contains("<td>done</td><td>4</td>"));
    assert!(text.contains("In every run: d0 = 1.5"), "the fixed parameters said once");
    // the campaign itself at the top: description, base scene, sweep, the code's commit
    for said in [
        "From <code>",
        "<i>two stiffnesses beside two walls</i>",
        "Base scene: n = 5 nodes a side, E_G = 8, Ca = 0.01, kappa l_min = 2.1842, a wall (alpha = 0 deg, d0 = 1.5, d_lim = 0.1); t_end = 20, integrator rkc, tol = 0.0001.",
        "Swept: alpha_deg (2 values), e_g (2 values).",
        &format!("(commit <code>{}</code>", env!("SETTLE_GIT_COMMIT")),
    ] {
        assert!(text.contains(said), "the report does not say {said:?}");
    }
    // attempts numbered within their job, as "1 attempt(s) used" counts them, whatever
    // the store's attempt ids (job 4's is 4)
    assert!(text.contains("1 attempt(s) used"), "{text}");
    assert_eq!(text.matches("\">1</td>").count(), 4, "each job's one attempt is its attempt 1");
    // a larger campaign than --sections: every job keeps its line, one has a section, the
    // table links each cell to its section or else its line
    let capped = dir.path().join("capped.html");
    let o =
        settle(&["report", "rep", "--db", &db, "--out", capped.to_str().unwrap(), "--sections", "1"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let small = std::fs::read_to_string(&capped).unwrap();
    assert_eq!(small.matches("<section class=\"job\"").count(), 1);
    assert_eq!(small.matches("<tr id=\"run-").count(), 4);
    assert!(small.contains("1 of the 4 jobs have a section below"), "{small}");
    let to_runs = small.matches("href=\"#run-").count();
    let to_sections = small.matches("class=\"label\" href=\"#job-").count();
    assert_eq!((to_runs, to_sections), (3, 1), "{small}");
    for id in 1..=4 {
        let linked = format!("href=\"#run-{id}\"");
        assert!(!small.contains(&linked) || small.contains(&format!("<tr id=\"run-{id}\">")), "{id}");
    }
    // bad input: a folder as --out, an unknown campaign; the good report stays as it was
    let e = settle(&["report", "rep", "--db", &db, "--out", dir.path().to_str().unwrap()], None);
    assert!(!e.status.success() && stderr(&e).contains("is a folder"), "{}", stderr(&e));
    let e = settle(&["report", "nope", "--db", &db], None);
    assert!(!e.status.success() && stderr(&e).contains("no campaign `nope`"), "{}", stderr(&e));
    assert_eq!(std::fs::read_to_string(&html).unwrap(), text);
    let browser =
        super::python_imports("selenium, PIL") && std::path::Path::new("/usr/bin/chromedriver").exists();
    if !super::required(browser, "chromium, chromium-driver and python3 with selenium and pillow") {
        return;
    }
    let script = write(dir.path(), "browser.py", BROWSER);
    let shot = dir.path().join("shot.png");
    let o = std::process::Command::new("python3")
        .args([&script, html.to_str().unwrap(), shot.to_str().unwrap(), &db])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("ok job-"));
}
