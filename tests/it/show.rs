//! `kitti-prep show` on the fixture frames: the colours of the drawn PNGs
//! at the box corners and centres, computed here from the label and calib
//! files with the formulas of docs/conventions.md (not with the library's
//! geometry), and its failure modes.

use std::path::{Path, PathBuf};

use crate::common::{self, fixture_dataset, fixture_ids, fixtures, run};
use image::{Rgb, RgbImage};
use kitti_prep::commands::show::{
    ANNOTATED, CANVAS, CENTER, CENTER_RADIUS, FALSE_POSITIVE, FRONT, MISSED, MISSED_GAP, PROJECTED,
    SECOND, TRUE_POSITIVE, WIREFRAME,
};

/// One object line, parsed here.
#[derive(Debug, Clone)]
struct Obj {
    line: usize,
    class: String,
    truncated: f64,
    occluded: i32,
    bbox: [f64; 4],
    hwl: [f64; 3],
    xyz: [f64; 3],
    ry: f64,
    tokens: Vec<String>,
}

fn parse_objects(text: &str) -> Vec<Obj> {
    text.lines()
        .enumerate()
        .filter_map(|(i, line)| {
            let t: Vec<String> = line.split_whitespace().map(str::to_owned).collect();
            if t.len() < 15 {
                return None;
            }
            let f = |k: usize| t[k].parse::<f64>().unwrap();
            Some(Obj {
                line: i + 1,
                class: t[0].clone(),
                truncated: f(1),
                occluded: t[2].parse().unwrap(),
                bbox: [f(4), f(5), f(6), f(7)],
                hwl: [f(8), f(9), f(10)],
                xyz: [f(11), f(12), f(13)],
                ry: f(14),
                tokens: t,
            })
        })
        .collect()
}

fn objects(root: &Path, id: &str) -> Vec<Obj> {
    let p = root.join("training/label_2").join(format!("{id}.txt"));
    parse_objects(&std::fs::read_to_string(p).unwrap())
}

fn p2(root: &Path, id: &str) -> [f64; 12] {
    let p = root.join("training/calib").join(format!("{id}.txt"));
    let text = std::fs::read_to_string(p).unwrap();
    let line = text.lines().find(|l| l.starts_with("P2:")).unwrap();
    let v: Vec<f64> = line[3..]
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    v.try_into().unwrap()
}

/// Homogeneous pinhole projection with P2: divide by the third row.
fn project(p: &[f64; 12], x: f64, y: f64, z: f64) -> [f64; 2] {
    let r = |k: usize| p[4 * k] * x + p[4 * k + 1] * y + p[4 * k + 2] * z + p[4 * k + 3];
    [r(0) / r(2), r(1) / r(2)]
}

/// The 8 corners of docs/conventions.md section 2: 0..3 bottom, i + 4
/// above i, 0, 1, 4, 5 the front (+l/2) face.
fn corners(o: &Obj) -> Vec<[f64; 3]> {
    let [h, w, l] = o.hwl;
    let xs = [
        l / 2.0,
        l / 2.0,
        -l / 2.0,
        -l / 2.0,
        l / 2.0,
        l / 2.0,
        -l / 2.0,
        -l / 2.0,
    ];
    let ys = [0.0, 0.0, 0.0, 0.0, -h, -h, -h, -h];
    let zs = [
        w / 2.0,
        -w / 2.0,
        -w / 2.0,
        w / 2.0,
        w / 2.0,
        -w / 2.0,
        -w / 2.0,
        w / 2.0,
    ];
    let (s, c) = o.ry.sin_cos();
    (0..8)
        .map(|i| {
            [
                c * xs[i] + s * zs[i] + o.xyz[0],
                ys[i] + o.xyz[1],
                -s * xs[i] + c * zs[i] + o.xyz[2],
            ]
        })
        .collect()
}

/// The projected corners, when the whole box is in front of the camera
/// and inside the image (then the projected 2D box is their bounds, no
/// clipping involved).
fn projected_corners_inside(p: &[f64; 12], o: &Obj, size: (u32, u32)) -> Option<Vec<[f64; 2]>> {
    let c = corners(o);
    if c.iter().any(|c| c[2] < 0.5) {
        return None;
    }
    let px: Vec<[f64; 2]> = c.iter().map(|c| project(p, c[0], c[1], c[2])).collect();
    let inside = px.iter().all(|q| {
        q[0] >= 0.0 && q[1] >= 0.0 && q[0] <= size.0 as f64 - 1.0 && q[1] <= size.1 as f64 - 1.0
    });
    inside.then_some(px)
}

fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * d[0]).powi(2) + (p[1] - a[1] - t * d[1]).powi(2)).sqrt()
}

fn bounds(px: &[[f64; 2]]) -> [f64; 4] {
    let mut b = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    for q in px {
        b[0] = b[0].min(q[0]);
        b[1] = b[1].min(q[1]);
        b[2] = b[2].max(q[0]);
        b[3] = b[3].max(q[1]);
    }
    b
}

fn box_corners_px(b: [f64; 4]) -> [(f64, f64); 4] {
    [(b[0], b[1]), (b[2], b[1]), (b[2], b[3]), (b[0], b[3])]
}

fn pixel(img: &RgbImage, x: f64, y: f64) -> Rgb<u8> {
    *img.get_pixel(x.round() as u32, y.round() as u32)
}

/// The labels' difficulty as the targets see it (devkit limits, height
/// y2 - y1 + 1) and the default skip rules of `kitti-prep targets`
/// (Pedestrian, Car, Cyclist; 2 <= z <= 65; unknown difficulty skipped).
fn kept_by_targets(o: &Obj) -> bool {
    let height = o.bbox[3] - o.bbox[1] + 1.0;
    let known = [(40.0, 0, 0.15), (25.0, 1, 0.3), (25.0, 2, 0.5)]
        .iter()
        .any(|&(h, occ, tr)| height >= h && o.occluded <= occ && o.truncated <= tr);
    ["Pedestrian", "Car", "Cyclist"].contains(&o.class.as_str())
        && known
        && o.xyz[2] >= 2.0
        && o.xyz[2] <= 65.0
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn read_png(p: &Path) -> RgbImage {
    image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgb8()
}

fn frame_size(id: &str) -> (u32, u32) {
    let p = fixtures()
        .join("training/image_2")
        .join(format!("{id}.png"));
    image::image_dimensions(p).unwrap()
}

/// Runs show on all six fixture frames with `extra` flags into `out`.
fn show_all(out: &Path, extra: &[&str]) -> common::Run {
    let mut args = vec!["show".to_string(), s(&fixtures())];
    args.extend(fixture_ids());
    args.extend(["--out".to_string(), s(out)]);
    args.extend(extra.iter().map(|a| a.to_string()));
    let r = run(&args);
    r.expect_code(0);
    r
}

#[test]
fn annotated_and_projected_box_corners_carry_their_colours() {
    let tmp = tempfile::tempdir().unwrap();
    let (ann, proj) = (tmp.path().join("ann"), tmp.path().join("proj"));
    let r = show_all(&ann, &["--boxes", "annotated"]);
    for id in fixture_ids() {
        assert!(r.stdout.contains(&format!("{id}: ")), "{}", r.stdout);
    }
    show_all(&proj, &["--boxes", "projected"]);
    let (mut n_ann, mut n_proj) = (0, 0);
    for id in fixture_ids() {
        let size = frame_size(&id);
        let a = read_png(&ann.join(format!("{id}.png")));
        let p = read_png(&proj.join(format!("{id}.png")));
        // The frame's image is the top of the picture, the legend below.
        assert_eq!(a.width(), size.0);
        assert!(a.height() > size.1);
        let cam = p2(&fixtures(), &id);
        for o in objects(&fixtures(), &id)
            .iter()
            .filter(|o| o.class != "DontCare")
        {
            for (x, y) in box_corners_px(o.bbox) {
                assert_eq!(
                    pixel(&a, x, y),
                    ANNOTATED,
                    "{id} line {} corner ({x}, {y})",
                    o.line
                );
                n_ann += 1;
            }
            if let Some(px) = projected_corners_inside(&cam, o, size) {
                for (x, y) in box_corners_px(bounds(&px)) {
                    assert_eq!(
                        pixel(&p, x, y),
                        PROJECTED,
                        "{id} line {} ({x}, {y})",
                        o.line
                    );
                    n_proj += 1;
                }
            }
        }
    }
    // Every object of the six frames, and most of them wholly inside.
    assert_eq!(n_ann, 4 * 10);
    assert!(n_proj >= 4 * 8, "{n_proj}");
}

#[test]
fn centres_wireframes_and_skipped_objects() {
    let tmp = tempfile::tempdir().unwrap();
    let (c, w) = (tmp.path().join("c"), tmp.path().join("w"));
    show_all(&c, &["--boxes", "center"]);
    show_all(&w, &["--boxes", "3d"]);
    let (mut kept, mut skipped, mut fronts, mut rears) = (0, 0, 0, 0);
    for id in fixture_ids() {
        let size = frame_size(&id);
        let ci = read_png(&c.join(format!("{id}.png")));
        let wi = read_png(&w.join(format!("{id}.png")));
        let cam = p2(&fixtures(), &id);
        for o in objects(&fixtures(), &id)
            .iter()
            .filter(|o| o.class != "DontCare")
        {
            // The 3D centre is (x, y - h/2, z).
            let [u, v] = project(&cam, o.xyz[0], o.xyz[1] - o.hwl[0] / 2.0, o.xyz[2]);
            if kept_by_targets(o) {
                // A filled dot for objects with a target.
                assert_eq!(pixel(&ci, u, v), CENTER, "{id} line {} centre", o.line);
                kept += 1;
            } else {
                // A ring for skipped ones: white from radius - 1 to radius
                // + 0.5 (the pixel nearest u + r - 0.25 is within that).
                let x = u + CENTER_RADIUS - 0.25;
                assert_eq!(pixel(&ci, x, v), CENTER, "{id} line {}", o.line);
                skipped += 1;
            }
            if let (true, Some(px)) = (kept_by_targets(o), projected_corners_inside(&cam, o, size))
            {
                // The front face (corners 0, 1, 4) is drawn red on top.
                for k in [0, 1, 4] {
                    assert_eq!(
                        pixel(&wi, px[k][0], px[k][1]),
                        FRONT,
                        "{id} line {} corner {k}",
                        o.line
                    );
                }
                // Rear corners are green, unless one of the front face's
                // lines (edges and diagonals) passes within 3 px.
                let front_lines = [(0, 1), (1, 5), (5, 4), (4, 0), (0, 5), (1, 4)];
                for k in [2, 3, 6, 7] {
                    let q = [px[k][0].round(), px[k][1].round()];
                    let near_front = front_lines
                        .iter()
                        .any(|&(i, j)| segment_distance(q, px[i], px[j]) < 3.0);
                    let got = pixel(&wi, px[k][0], px[k][1]);
                    if near_front {
                        assert!(
                            got == WIREFRAME || got == FRONT,
                            "{id} line {} corner {k}",
                            o.line
                        );
                    } else {
                        assert_eq!(got, WIREFRAME, "{id} line {} rear corner {k}", o.line);
                        rears += 1;
                    }
                }
                fronts += 1;
            }
        }
    }
    // 000000 Pedestrian, 000002 Car, 000003 Car, 000004 Car, 000005
    // Pedestrian have targets; the Truck, Misc, the small far Car and
    // Cyclist of 000001 and the far Car of 000004 are skipped.
    assert_eq!((kept, skipped), (5, 5));
    assert!(fronts >= 4, "{fronts}");
    assert!(rears >= 8, "{rears}");
}

#[test]
fn skipped_objects_are_dashed_and_their_reasons_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run([
        "show",
        &s(&fixtures()),
        "000002",
        "--out",
        &s(tmp.path()),
        "--boxes",
        "annotated",
    ]);
    r.expect_code(0);
    assert!(
        r.stdout.contains("2 objects: 1 kept, 1 skipped (class 1)"),
        "{}",
        r.stdout
    );
    let img = read_png(&tmp.path().join("000002.png"));
    let objs = objects(&fixtures(), "000002");
    // The share of the top edge's row painted in the annotated colour.
    let painted = |o: &Obj| {
        let y = o.bbox[1].round() as u32;
        let xs = o.bbox[0].round() as u32..=o.bbox[2].round() as u32;
        let n = xs.clone().count() as f64;
        xs.filter(|x| *img.get_pixel(*x, y) == ANNOTATED).count() as f64 / n
    };
    let misc = objs.iter().find(|o| o.class == "Misc").unwrap();
    let car = objs.iter().find(|o| o.class == "Car").unwrap();
    assert!(!kept_by_targets(misc) && kept_by_targets(car));
    let (m, c) = (painted(misc), painted(car));
    assert!(
        m > 0.5 && m < 0.9,
        "Misc (skipped) top edge {m}: should be dashed"
    );
    assert!(c > 0.97, "Car (kept) top edge {c}: should be solid");
}

#[test]
fn heatmap_peaks_at_the_projected_centre_cell() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run([
        "show",
        &s(&fixtures()),
        "000003",
        "--out",
        &s(tmp.path()),
        "--boxes",
        "heatmap",
    ]);
    r.expect_code(0);
    let img = read_png(&tmp.path().join("000003.png"));
    let orig = read_png(&fixtures().join("training/image_2/000003.png"));
    let (w, h) = orig.dimensions();
    let car = objects(&fixtures(), "000003")
        .into_iter()
        .find(|o| o.class == "Car")
        .unwrap();
    assert!(kept_by_targets(&car));
    let cam = p2(&fixtures(), "000003");
    let [u, v] = project(&cam, car.xyz[0], car.xyz[1] - car.hwl[0] / 2.0, car.xyz[2]);
    // MonoDLE's resize to 1280x384 (scale by the width, centred), stride 4.
    let scale = 1280.0 / w as f64;
    let to_cell = |u: f64, v: f64| {
        (
            ((scale * (u - w as f64 / 2.0) + 640.0) / 4.0).floor(),
            ((scale * (v - h as f64 / 2.0) + 192.0) / 4.0).floor(),
        )
    };
    let cell = to_cell(u, v);
    // The image pixel nearest the centre of that cell.
    let (pu, pv) = (
        (((cell.0 + 0.5) * 4.0 - 640.0) / scale + w as f64 / 2.0).round(),
        (((cell.1 + 0.5) * 4.0 - 192.0) / scale + h as f64 / 2.0).round(),
    );
    assert_eq!(to_cell(pu, pv), cell);
    // Heat 1 there: yellow over the image at the overlay's full opacity.
    let a = kitti_prep::draw::raster::HEAT_ALPHA;
    let o = orig.get_pixel(pu as u32, pv as u32);
    let expect = |k: usize, c: f32| (o.0[k] as f32 * (1.0 - a) + c * a).round() as i32;
    let got = img.get_pixel(pu as u32, pv as u32);
    for (k, c) in [255.0, 255.0, 0.0].into_iter().enumerate() {
        assert!(
            (got.0[k] as i32 - expect(k, c)).abs() <= 1,
            "{got:?} vs {o:?}"
        );
    }
    // Far from every object the image is untouched.
    assert_eq!(img.get_pixel(300, 20), orig.get_pixel(300, 20));
}

/// The fixture frames with one frame's second label set shifted sideways
/// by 2 m and given a score, as a detector would report it.
fn shifted_detections(dir: &Path, id: &str) -> Obj {
    std::fs::create_dir_all(dir).unwrap();
    let car = objects(&fixtures(), id)
        .into_iter()
        .find(|o| o.class == "Car")
        .unwrap();
    let mut t = car.tokens.clone();
    t[11] = format!("{:.2}", car.xyz[0] + 2.0);
    for (token, v) in t[4..8].iter_mut().zip(car.bbox) {
        *token = format!("{:.2}", v + 40.0);
    }
    t.push("3.75".into());
    std::fs::write(dir.join(format!("{id}.txt")), t.join(" ") + "\n").unwrap();
    parse_objects(&(t.join(" ") + "\n")).remove(0)
}

#[test]
fn a_second_label_set_and_the_birds_eye_view() {
    let tmp = tempfile::tempdir().unwrap();
    let det = tmp.path().join("det");
    let shifted = shifted_detections(&det, "000003");
    let out = tmp.path().join("out");
    let r = run([
        "show",
        &s(&fixtures()),
        "000003",
        "--out",
        &s(&out),
        "--labels",
        &s(&det),
        "--bev",
    ]);
    r.expect_code(0);
    assert!(r.stdout.contains("second set 1 object"), "{}", r.stdout);
    let img = read_png(&out.join("000003.png"));
    let (w, h) = frame_size("000003");
    // The 2D box of the second set, on top of everything else.
    for (x, y) in box_corners_px(shifted.bbox) {
        assert_eq!(pixel(&img, x, y), SECOND, "({x}, {y})");
    }
    // Its projected centre: a magenta dot.
    let cam = p2(&fixtures(), "000003");
    let [u, v] = project(
        &cam,
        shifted.xyz[0],
        shifted.xyz[1] - shifted.hwl[0] / 2.0,
        shifted.xyz[2],
    );
    assert_eq!(pixel(&img, u, v), SECOND);
    // The bird's-eye view below the image: the ground truth's footprint in
    // green, the shifted one in magenta.
    assert!(img.height() >= h + 560 && img.width() >= w);
    let count = |c: Rgb<u8>| {
        (h..h + 560)
            .flat_map(|y| (0..560).map(move |x| (x, y)))
            .filter(|&(x, y)| *img.get_pixel(x, y) == c)
            .count()
    };
    assert!(count(WIREFRAME) > 50, "{}", count(WIREFRAME));
    assert!(count(SECOND) > 50, "{}", count(SECOND));
}

#[test]
fn a_repaired_folder_is_drawn_as_boxes_on_the_ground_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let fixed = tmp.path().join("fixed");
    run(["fix-boxes", &s(&fixtures()), "--out", &s(&fixed), "--quiet"]).expect_code(0);
    let out = tmp.path().join("out");
    show_all(&out, &["--labels", &s(&fixed), "--boxes", "annotated"]);
    let mut n = 0;
    for id in fixture_ids() {
        let img = read_png(&out.join(format!("{id}.png")));
        let text = std::fs::read_to_string(fixed.join(format!("{id}.txt"))).unwrap();
        for o in parse_objects(&text)
            .iter()
            .filter(|o| o.class != "DontCare")
        {
            for (x, y) in box_corners_px(o.bbox) {
                assert_eq!(pixel(&img, x, y), SECOND, "{id} line {} ({x}, {y})", o.line);
                n += 1;
            }
        }
    }
    assert_eq!(n, 40);
}

fn copy_of_fixtures(tmp: &Path) -> PathBuf {
    let root = tmp.join("ds");
    let ids = fixture_ids();
    let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
    fixture_dataset(&root, &ids);
    root
}

#[test]
fn a_missing_image_is_drawn_on_a_blank_canvas_of_the_frame_size() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_of_fixtures(tmp.path());
    std::fs::remove_file(root.join("training/image_2/000003.png")).unwrap();
    let out = tmp.path().join("out");
    let r = run(["show", &s(&root), "000003", "--out", &s(&out)]);
    r.expect_code(0);
    assert!(
        r.stderr
            .contains("no image: drawn on a blank 1242x375 canvas"),
        "{}",
        r.stderr
    );
    let img = read_png(&out.join("000003.png"));
    assert_eq!(img.width(), 1242);
    assert_eq!(*img.get_pixel(1000, 50), CANVAS);
    for (x, y) in box_corners_px(objects(&root, "000003")[0].bbox) {
        assert_eq!(pixel(&img, x, y), ANNOTATED);
    }
    // The size flag sets the canvas.
    let r = run([
        "show",
        &s(&root),
        "000003",
        "--out",
        &s(&out),
        "--image-size",
        "1224x370",
    ]);
    r.expect_code(0);
    assert!(
        r.stderr
            .contains("1224x370 canvas (size from --image-size)"),
        "{}",
        r.stderr
    );
    let img = read_png(&out.join("000003.png"));
    assert_eq!(img.width(), 1224);
    assert_eq!(*img.get_pixel(1000, 50), CANVAS);
}

#[test]
fn bad_frames_are_reported_and_the_others_still_drawn() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_of_fixtures(tmp.path());
    // A PNG that is not one.
    std::fs::remove_file(root.join("training/image_2/000004.png")).unwrap();
    std::fs::write(root.join("training/image_2/000004.png"), b"not a png").unwrap();
    let out = tmp.path().join("out");
    let r = run([
        "show",
        &s(&root),
        "000000",
        "999999",
        "000004",
        "000005.png",
        "--out",
        &s(&out),
    ]);
    r.expect_code(1);
    assert!(
        r.stderr.contains("frame '999999': no such frame in"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr.contains("000004.png") && r.stderr.contains("not a PNG"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("did you mean '000005'"), "{}", r.stderr);
    assert!(
        r.stderr.contains("3 of 4 frames could not be drawn"),
        "{}",
        r.stderr
    );
    let written = common::dir_names(&out);
    assert_eq!(written, vec!["000000.png"]);

    // Usage errors: nothing to draw, an input folder as output, a second
    // set that is not a folder, a missing file of the second set.
    run(["show", &s(&root), "--out", &s(&out)]).expect_code(2);
    let image_dir = root.join("training/image_2");
    let before = std::fs::read(image_dir.join("000000.png")).unwrap();
    let r = run(["show", &s(&root), "000000", "--out", &s(&image_dir)]);
    r.expect_code(2);
    assert!(
        r.stderr.contains("never writes into its inputs"),
        "{}",
        r.stderr
    );
    assert_eq!(std::fs::read(image_dir.join("000000.png")).unwrap(), before);
    let r = run([
        "show",
        &s(&root),
        "000000",
        "--out",
        &s(&out),
        "--labels",
        &s(&tmp.path().join("nope")),
    ]);
    r.expect_code(2);
    assert!(r.stderr.contains("not a directory"), "{}", r.stderr);
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let r = run([
        "show",
        &s(&root),
        "000000",
        "--out",
        &s(&out),
        "--labels",
        &s(&empty),
    ]);
    r.expect_code(1);
    assert!(
        r.stderr
            .contains("000000.txt: second label file (--labels): does not exist"),
        "{}",
        r.stderr
    );
}

#[test]
fn a_split_draws_its_frames_and_no_temp_files_are_left() {
    let tmp = tempfile::tempdir().unwrap();
    let split = tmp.path().join("two.txt");
    std::fs::write(&split, "000001\n000002\n000001\n").unwrap();
    let out = tmp.path().join("out");
    let r = run([
        "show",
        &s(&fixtures()),
        "--split",
        &s(&split),
        "--out",
        &s(&out),
        "--boxes",
        "annotated",
    ]);
    r.expect_code(0);
    assert_eq!(common::dir_names(&out), vec!["000001.png", "000002.png"]);
}

/// `--pred`: the detections in the colours of the devkit's verdict (2D,
/// official IoU, moderate) and the missed objects outlined. Frame 000004:
/// its first car detected with its own box (a true positive), a detection
/// overlapping nothing (a false positive), its second car too small for
/// moderate (not missed); frame 000002 has no result file: its car is
/// missed.
#[test]
fn detector_results_in_the_colours_of_their_verdict() {
    let tmp = tempfile::tempdir().unwrap();
    let pred = tmp.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    let car = objects(&fixtures(), "000004")[0].tokens.join(" ");
    let false_box = [700.0, 180.0, 760.0, 230.0];
    std::fs::write(
        pred.join("000004.txt"),
        format!(
            "{car} 0.7\nCar -1 -1 0.0 700.00 180.00 760.00 230.00 1.50 1.60 3.90 4.00 1.70 25.00 0.00 0.8\n"
        ),
    )
    .unwrap();
    let out = tmp.path().join("out");
    let r = run([
        "show",
        &s(&fixtures()),
        "000004",
        "000002",
        "--pred",
        &s(&pred),
        "--boxes",
        "annotated",
        "--out",
        &s(&out),
    ]);
    r.expect_code(0);
    assert!(
        r.stdout
            .contains("2 detections: 1 true positive, 1 false positive, 0 missed"),
        "{}",
        r.stdout
    );
    assert!(r
        .stdout
        .contains("0 detections: 0 true positive, 0 false positive, 1 missed"));
    let img = read_png(&out.join("000004.png"));
    let found = objects(&fixtures(), "000004")[0].bbox;
    for (x, y) in box_corners_px(found) {
        assert_eq!(pixel(&img, x, y), TRUE_POSITIVE, "({x}, {y})");
    }
    for (x, y) in box_corners_px(false_box) {
        assert_eq!(pixel(&img, x, y), FALSE_POSITIVE, "({x}, {y})");
    }
    let small = objects(&fixtures(), "000004")[1].bbox;
    let [x1, y1, ..] = small;
    let g = MISSED_GAP;
    assert_ne!(pixel(&img, x1 - g, y1 - g), MISSED);
    let img = read_png(&out.join("000002.png"));
    let car = objects(&fixtures(), "000002")
        .into_iter()
        .find(|o| o.class == "Car")
        .unwrap();
    let [x1b, y1b, x2b, y2b] = car.bbox;
    for (x, y) in box_corners_px([x1b - g, y1b - g, x2b + g, y2b + g]) {
        assert_eq!(pixel(&img, x, y), MISSED, "({x}, {y})");
    }
    let both = run([
        "show",
        &s(&fixtures()),
        "000004",
        "--pred",
        &s(&pred),
        "--labels",
        &s(&pred),
        "--out",
        &s(&out),
    ]);
    both.expect_code(2);
}
