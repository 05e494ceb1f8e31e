//! `kitti-prep serve` over HTTP: the real binary on 127.0.0.1 with a free
//! port, stopped by the test (and by itself after a bounded number of
//! requests or seconds). A minimal HTTP/1.0 client on std's TcpStream.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};

use crate::common::{fixture_dataset, fixtures, run, shared_kitti, BIN};

/// A running server; killed on drop if it has not stopped.
struct Server {
    child: Child,
    addr: String,
    first_line: String,
}

impl Server {
    fn start(args: &[&str]) -> Server {
        let mut child = Command::new(BIN)
            .arg("serve")
            .args(args)
            .args([
                "--port",
                "0",
                "--stop-after",
                "300",
                "--max-requests",
                "200",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("kitti-prep serve starts");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let addr = line
            .split("http://")
            .nth(1)
            .and_then(|s| s.split('/').next())
            .unwrap_or_else(|| {
                let mut err = String::new();
                child.stderr.take().unwrap().read_to_string(&mut err).ok();
                panic!("no address in {line:?}; stderr:\n{err}")
            })
            .to_string();
        assert!(addr.starts_with("127.0.0.1:"), "{addr}");
        Server {
            child,
            addr,
            first_line: line,
        }
    }

    /// GET `path`: status and body.
    fn get(&self, path: &str) -> (u16, Vec<u8>) {
        let mut s = TcpStream::connect(&self.addr).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.0\r\nHost: {}\r\nConnection: close\r\n\r\n",
            self.addr
        )
        .unwrap();
        let mut raw = Vec::new();
        s.read_to_end(&mut raw).unwrap();
        let end = raw
            .windows(4)
            .position(|w| w == b"\r\n\r\n")
            .expect("a header");
        let head = String::from_utf8_lossy(&raw[..end]).into_owned();
        let status: u16 = head
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("no status in {head}"));
        (status, raw[end + 4..].to_vec())
    }

    fn json(&self, path: &str) -> (u16, serde_json::Value) {
        let (status, body) = self.get(path);
        let v = serde_json::from_slice(&body).unwrap_or_else(|e| {
            panic!("{path}: not JSON ({e}): {}", String::from_utf8_lossy(&body))
        });
        (status, v)
    }

    /// Sends SIGINT (Ctrl-C) and returns the exit code.
    fn interrupt(mut self) -> i32 {
        // SAFETY: kill on our own child's pid.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGINT) };
        let status = self.child.wait().unwrap();
        status.code().unwrap_or(-1)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn paths_outside_the_split_are_404_and_ctrl_c_exits_0() {
    let s = Server::start(&[fixtures().to_str().unwrap(), "--split", "trainval"]);
    assert!(s.first_line.contains("6 frames"), "{}", s.first_line);
    assert_eq!(s.get("/").0, 200);
    assert_eq!(s.get("/frame/000003").0, 200);
    for bad in [
        "/frame/..%2F..%2Fetc%2Fpasswd",
        "/frame/../../etc/passwd",
        "/api/frame/..%2F..%2Fetc%2Fpasswd",
        "/img/frame/..%2F..%2Fetc%2Fpasswd.png",
        "/img/frame/%2Fetc%2Fpasswd.png",
        "/frame/000006",
        "/static/..%2F..%2FCargo.toml",
        "/etc/passwd",
    ] {
        let (status, body) = s.get(bad);
        assert_eq!(status, 404, "{bad}: {}", String::from_utf8_lossy(&body));
        assert!(!String::from_utf8_lossy(&body).contains("root:"), "{bad}");
    }
    // A frame of the split: its picture.
    let (status, png) = s.get("/img/frame/000003.png?bev=1");
    assert_eq!(status, 200);
    assert!(png.starts_with(b"\x89PNG"));
    assert_eq!(s.interrupt(), 0);
}

#[test]
fn page_sizes_are_bounded_and_filters_count() {
    let s = Server::start(&[fixtures().to_str().unwrap(), "--split", "trainval"]);
    let (status, err) = s.json("/api/objects?size=1001");
    assert_eq!(status, 400);
    assert!(err["error"].as_str().unwrap().contains("size"), "{err}");
    assert_eq!(s.json("/api/objects?size=0").0, 400);
    assert_eq!(s.json("/api/objects?depth=far").0, 400);
    let (status, all) = s.json("/api/objects?size=1000");
    assert_eq!(status, 200);
    // The fixture's label lines, DontCare left out, counted here.
    let mut expected = 0;
    let mut cars_beyond_30 = 0;
    for id in crate::common::fixture_ids() {
        let text =
            std::fs::read_to_string(fixtures().join(format!("training/label_2/{id}.txt"))).unwrap();
        for line in text.lines() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f[0] != "DontCare" {
                expected += 1;
                let z: f64 = f[13].parse().unwrap();
                if f[0] == "Car" && z >= 30.0 {
                    cars_beyond_30 += 1;
                }
            }
        }
    }
    assert_eq!(all["counts"]["total"], expected);
    assert_eq!(all["rows"].as_array().unwrap().len(), expected);
    let (_, cars) = s.json("/api/objects?class=Car&depth=30-inf&sort=-depth&size=1");
    assert_eq!(cars["counts"]["total"], cars_beyond_30);
    assert_eq!(cars["rows"].as_array().unwrap().len(), 1);
    assert!(cars_beyond_30 >= 2, "{cars_beyond_30}");
    // Frame 000001's three far objects are all skipped by targets
    // (docs/show.md): a Truck for its class.
    let (_, skipped) = s.json("/api/objects?frame=000001&target=class");
    assert_eq!(skipped["counts"]["class"]["Truck"], 1, "{skipped}");
}

#[test]
fn a_broken_label_file_is_listed_with_its_place() {
    let dir = tempfile::tempdir().unwrap();
    fixture_dataset(dir.path(), &["000000", "000001", "000002"]);
    let label = dir.path().join("training/label_2/000001.txt");
    let mut text = std::fs::read_to_string(&label).unwrap();
    text.push_str("Car 0.00 0 oops 1 2 3 4 1.5 1.6 3.9 1 1.7 20 0\n");
    std::fs::write(&label, &text).unwrap();
    let bad_line = text.lines().count();
    let s = Server::start(&[dir.path().to_str().unwrap()]);
    let (_, meta) = s.json("/api/meta");
    assert!(meta["errors"].as_u64().unwrap() >= 1, "{meta}");
    let (_, problems) = s.json("/api/problems");
    let texts: Vec<&str> = problems
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["text"].as_str().unwrap())
        .collect();
    let place = format!("000001.txt:{bad_line}");
    assert!(
        texts
            .iter()
            .any(|t| t.contains(&place) && t.contains("alpha")),
        "{texts:?}"
    );
    // The server goes on: the other frames are served, the broken one's
    // picture answers with its located problem.
    assert_eq!(s.get("/img/frame/000002.png").0, 200);
    let (status, err) = s.json("/img/frame/000001.png");
    assert_eq!(status, 422);
    assert!(err["error"].as_str().unwrap().contains(&place), "{err}");
    let (_, frame) = s.json("/api/frame/000001");
    assert!(!frame["problems"].as_array().unwrap().is_empty());
    // Nothing was written into the inputs.
    assert_eq!(std::fs::read_to_string(&label).unwrap(), text);
}

#[test]
fn a_port_taken_is_a_clear_error() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let r = run([
        "serve",
        fixtures().to_str().unwrap(),
        "--port",
        &port,
        "--stop-after",
        "5",
    ]);
    r.expect_code(2);
    assert!(
        r.stderr
            .contains(&format!("127.0.0.1:{port}: cannot listen"))
            && r.stderr.contains("--port"),
        "{}",
        r.stderr
    );
}

#[test]
fn the_server_stops_itself_after_its_requests() {
    let mut child = Command::new(BIN)
        .args(["serve", fixtures().to_str().unwrap(), "--port", "0"])
        .args(["--max-requests", "2", "--stop-after", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .split("http://")
        .nth(1)
        .unwrap()
        .split('/')
        .next()
        .unwrap();
    for _ in 0..2 {
        let mut s = TcpStream::connect(addr).unwrap();
        s.write_all(b"GET /api/meta HTTP/1.0\r\n\r\n").unwrap();
        let mut out = Vec::new();
        s.read_to_end(&mut out).unwrap();
        assert!(out.starts_with(b"HTTP/1.1 200") || out.starts_with(b"HTTP/1.0 200"));
    }
    assert_eq!(child.wait().unwrap().code(), Some(0));
}

/// The shared val split with the shared detections: the API's counts of a
/// filter equal those of the same filter over `eval --matches`' rows, and
/// a frame's picture is `show --pred`'s PNG byte for byte.
#[test]
fn shared_val_counts_equal_eval_matches_and_pictures_equal_show() {
    let Some(root) = shared_kitti("serve against eval --matches") else {
        return;
    };
    let pred = root.join("predictions/pointgnn_car_val");
    let dir = tempfile::tempdir().unwrap();
    let csv_path = dir.path().join("matches.csv");
    run([
        "eval",
        "--gt",
        root.join("training/label_2").to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--split",
        "val",
        "--matches",
        csv_path.to_str().unwrap(),
    ])
    .expect_code(0);
    let mut reader = csv::Reader::from_path(&csv_path).unwrap();
    let headers = reader.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (metric, role, class, status, score) = (
        col("metric"),
        col("role"),
        col("class"),
        col("status"),
        col("score"),
    );
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    let count = |m: &str, r: &str, c: &str, st: &str, min_score: f64| {
        rows.iter()
            .filter(|x| {
                x[metric] == *m
                    && x[role] == *r
                    && x[class] == *c
                    && x[status] == *st
                    && (min_score == f64::NEG_INFINITY
                        || x[score].parse::<f64>().is_ok_and(|s| s >= min_score))
            })
            .count()
    };
    let s = Server::start(&[
        root.to_str().unwrap(),
        "--split",
        "val",
        "--pred",
        pred.to_str().unwrap(),
        "--image-sizes",
        root.join("image_sizes_derived.tsv").to_str().unwrap(),
    ]);
    let api = |q: &str| -> u64 {
        let (status, v) = s.json(&format!("/api/objects?{q}&size=1"));
        assert_eq!(status, 200, "{q}: {v}");
        v["counts"]["total"].as_u64().unwrap()
    };
    let cases = [
        (
            "2d",
            "fp",
            0.5,
            "source=pointgnn_car_val&class=Car&status=fp&score=0.5-inf",
        ),
        (
            "3d",
            "tp",
            f64::NEG_INFINITY,
            "source=pointgnn_car_val&class=Car&status=tp&metric=3d",
        ),
        (
            "bev",
            "ignored",
            f64::NEG_INFINITY,
            "source=pointgnn_car_val&class=Car&status=ignored&metric=bev",
        ),
    ];
    for (m, st, min, q) in cases {
        let expected = count(m, "det", "Car", st, min);
        assert!(expected > 0, "{q}");
        assert_eq!(api(q) as usize, expected, "{q}");
    }
    for m in ["2d", "3d"] {
        let expected = count(m, "gt", "Car", "fn", f64::NEG_INFINITY);
        assert_eq!(
            api(&format!("source=gt&class=Car&status=fn&metric={m}")) as usize,
            expected,
            "{m}"
        );
    }
    // Frame 000001 has an image in the shared data; 000006 has none (a
    // blank canvas of its size from the table).
    let out = dir.path().join("show");
    for (id, bev) in [("000001", true), ("000006", false)] {
        let mut args = vec![
            "show".to_string(),
            root.display().to_string(),
            id.to_string(),
            "--pred".into(),
            pred.display().to_string(),
            "--image-sizes".into(),
            root.join("image_sizes_derived.tsv").display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ];
        let mut q = format!("/img/frame/{id}.png?pred=pointgnn_car_val");
        if bev {
            args.push("--bev".into());
            q.push_str("&bev=1");
        }
        run(&args).expect_code(0);
        let want = std::fs::read(out.join(format!("{id}.png"))).unwrap();
        let (status, got) = s.get(&q);
        assert_eq!(status, 200);
        assert!(got == want, "{q}: the served picture differs from show's");
    }
    // The augmentation preview is show --augment's picture.
    run([
        "show",
        root.to_str().unwrap(),
        "000001",
        "--augment",
        "flip,scale=0.8",
        "--out",
        out.join("aug").to_str().unwrap(),
    ])
    .expect_code(0);
    let want = std::fs::read(out.join("aug/000001.png")).unwrap();
    let (status, got) = s.get("/img/frame/000001.png?augment=flip%2Cscale%3D0.8");
    assert_eq!(status, 200);
    assert!(got == want, "augmented picture differs from show's");
}

#[test]
fn every_dataset_profile_is_served() {
    for (name, root) in crate::datasets::roots() {
        let profile = kitti_prep::kitti::profile::DatasetProfile::resolve(name).unwrap();
        let ds = kitti_prep::kitti::Dataset::open_as(&root, profile).unwrap();
        let ids = ds.frame_ids_on_disk();
        let split = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(split.path(), ids.join("\n") + "\n").unwrap();
        let s = Server::start(&[
            root.to_str().unwrap(),
            "--dataset",
            name,
            "--split",
            split.path().to_str().unwrap(),
        ]);
        assert!(
            s.first_line.contains(&format!("{} frames", ids.len())),
            "{name}: {}",
            s.first_line
        );
        let (status, objects) = s.json("/api/objects?size=1000");
        assert_eq!(status, 200, "{name}");
        assert!(
            objects.to_string().contains("\"rows\""),
            "{name}: {objects}"
        );
        let (status, png) = s.get(&format!("/img/frame/{}.png?bev=1", ids[0]));
        assert_eq!(status, 200, "{name}: {}", String::from_utf8_lossy(&png));
        assert!(png.starts_with(b"\x89PNG"), "{name}");
        assert_eq!(s.interrupt(), 0, "{name}");
    }
}
