//! Writes a synthetic KITTI result folder from ground-truth labels, for
//! checking `kitti-prep eval` against the official devkit on data with known
//! properties: noise that grows with depth, missed objects, duplicates,
//! false positives (random, in DontCare regions, class confusions), all
//! three classes, and the quirks of real result files (trailing spaces,
//! blank lines, CRLF, unnormalised or tied scores).
//!
//! ```text
//! cargo run --release --example synth_predictions -- \
//!     --gt ../shared/kitti/training/label_2 --split ../shared/kitti/ImageSets/val.txt \
//!     --profile harsh --seed 2 --out /tmp/pred_harsh
//! ```
//!
//! Profiles: `mild` (a good detector), `harsh` (a poor one), `exact` (the
//! labels themselves with a score, optionally moved by `--shift` metres in
//! x, y and z).

use std::path::{Path, PathBuf};

use clap::{Parser, ValueEnum};
use kitti_prep::geometry::projection::{project_box, ClipMode, Divisor, DEFAULT_NEAR_PLANE};
use kitti_prep::geometry::{Box3d, Rect};
use kitti_prep::kitti::calib::parse_calib;
use kitti_prep::kitti::label::{parse_labels, ScoreField};
use kitti_prep::kitti::{Label, ObjectClass};

#[derive(Debug, Parser)]
struct Args {
    /// Ground-truth label folder; its sibling calib/ is used to project the
    /// random false positives.
    #[arg(long)]
    gt: PathBuf,
    /// File of frame ids.
    #[arg(long)]
    split: PathBuf,
    /// Output folder (created; must not exist or be empty).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_enum, default_value_t = Profile::Mild)]
    profile: Profile,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// For `exact`: metres added to x, y and z.
    #[arg(long, default_value_t = 0.0)]
    shift: f64,
    /// Leave out the files of frames without detections.
    #[arg(long)]
    omit_empty: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Profile {
    Mild,
    Harsh,
    Exact,
}

/// How a simulated detector errs.
struct Knobs {
    /// Miss probability: base, per metre of depth, per occlusion level.
    miss: (f64, f64, f64),
    /// Depth noise sigma: constant and per metre of depth.
    depth_sigma: (f64, f64),
    /// Lateral (x) and vertical (y) noise sigma per metre of depth.
    lateral_sigma: f64,
    /// Relative sigma of h, w, l.
    size_sigma: f64,
    /// Heading noise sigma (radians) and probability of a flip by pi.
    heading: (f64, f64),
    /// 2D box noise: pixels plus a fraction of the box size.
    box_sigma: (f64, f64),
    /// Expected random false positives per frame.
    false_positives: f64,
    /// Probability that a detected object is detected twice.
    duplicate: f64,
    /// Probability of a Pedestrian/Cyclist swap.
    confusion: f64,
    /// Probability of a detection inside each DontCare region.
    in_dontcare: f64,
    /// Decimals of the written score (2 gives many ties).
    score_decimals: usize,
}

impl Profile {
    fn knobs(self) -> Knobs {
        match self {
            Profile::Mild => Knobs {
                miss: (0.03, 0.004, 0.08),
                depth_sigma: (0.05, 0.012),
                lateral_sigma: 0.004,
                size_sigma: 0.04,
                heading: (0.06, 0.02),
                box_sigma: (1.0, 0.02),
                false_positives: 0.4,
                duplicate: 0.05,
                confusion: 0.02,
                in_dontcare: 0.1,
                score_decimals: 4,
            },
            Profile::Harsh => Knobs {
                miss: (0.08, 0.008, 0.15),
                depth_sigma: (0.1, 0.04),
                lateral_sigma: 0.01,
                size_sigma: 0.1,
                heading: (0.25, 0.08),
                box_sigma: (3.0, 0.06),
                false_positives: 2.0,
                duplicate: 0.15,
                confusion: 0.08,
                in_dontcare: 0.4,
                score_decimals: 2,
            },
            Profile::Exact => Knobs {
                miss: (0.0, 0.0, 0.0),
                depth_sigma: (0.0, 0.0),
                lateral_sigma: 0.0,
                size_sigma: 0.0,
                heading: (0.0, 0.0),
                box_sigma: (0.0, 0.0),
                false_positives: 0.0,
                duplicate: 0.0,
                confusion: 0.0,
                in_dontcare: 0.0,
                score_decimals: 2,
            },
        }
    }
}

/// splitmix64 with Box-Muller normals: deterministic and dependency-free.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn normal(&mut self, sigma: f64) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    fn poisson(&mut self, lambda: f64) -> usize {
        let (limit, mut k, mut p) = ((-lambda).exp(), 0, 1.0);
        loop {
            p *= self.uniform();
            if p <= limit {
                return k;
            }
            k += 1;
        }
    }
}

fn wrap_angle(a: f64) -> f64 {
    let t = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    t - std::f64::consts::PI
}

/// A detection to be written.
struct Det {
    class: &'static str,
    alpha: f64,
    bbox: Rect,
    b: Box3d,
    score: f64,
}

fn noisy(l: &Label, class: &'static str, k: &Knobs, rng: &mut Rng, image: Rect) -> Det {
    let z = l.z.max(1.0);
    let dz = rng.normal(k.depth_sigma.0 + k.depth_sigma.1 * z);
    let dx = rng.normal(k.lateral_sigma * z);
    let dy = rng.normal(0.3 * k.lateral_sigma * z);
    let mut dry = rng.normal(k.heading.0);
    if rng.chance(k.heading.1) {
        dry += std::f64::consts::PI;
    }
    let scale = |v: f64, rng: &mut Rng| v * (1.0 + rng.normal(k.size_sigma)).clamp(0.5, 1.5);
    let b = Box3d {
        h: scale(l.h, rng),
        w: scale(l.w, rng),
        l: scale(l.l, rng),
        x: l.x + dx,
        y: l.y + dy,
        z: l.z + dz,
        ry: wrap_angle(l.ry + dry),
    };
    let (bw, bh) = (l.bbox.width(), l.bbox.height());
    let jitter = |size: f64, rng: &mut Rng| rng.normal(k.box_sigma.0 + k.box_sigma.1 * size);
    let mut bbox = Rect::new(
        l.bbox.x1 + jitter(bw, rng),
        l.bbox.y1 + jitter(bh, rng),
        l.bbox.x2 + jitter(bw, rng),
        l.bbox.y2 + jitter(bh, rng),
    );
    bbox = bbox.clamp_to(&image).unwrap_or(l.bbox);
    // Unnormalised logit: high for close, accurate detections, lower with
    // the error made and with depth.
    let error = (dz.abs() / 2.0 + dx.abs() + dry.abs().min(1.0)).min(3.0);
    let score = 4.0 - 1.5 * error - 0.04 * z + rng.normal(1.0);
    Det {
        class,
        alpha: wrap_angle(l.alpha + dry),
        bbox,
        b,
        score,
    }
}

/// A random object in front of the camera, projected with the frame's P2.
fn random_false_positive(
    rng: &mut Rng,
    camera: &kitti_prep::geometry::Camera,
    size: (u32, u32),
) -> Option<Det> {
    let (class, h, w, l) = match (rng.uniform() * 3.0) as usize {
        0 => ("Car", 1.5, 1.6, 3.9),
        1 => ("Pedestrian", 1.75, 0.6, 0.8),
        _ => ("Cyclist", 1.7, 0.6, 1.75),
    };
    let z = 5.0 + rng.uniform() * 60.0;
    let x = (rng.uniform() - 0.5) * z * 1.2;
    let b = Box3d {
        h,
        w,
        l,
        x,
        y: 1.65 + rng.normal(0.2),
        z,
        ry: wrap_angle(rng.uniform() * std::f64::consts::TAU),
    };
    let p = project_box(
        &b,
        camera,
        size.0,
        size.1,
        ClipMode::Hull,
        DEFAULT_NEAR_PLANE,
    );
    let bbox = p.rect?;
    let alpha = wrap_angle(b.ry - b.x.atan2(b.z));
    Some(Det {
        class,
        alpha,
        bbox,
        b,
        score: rng.normal(1.0) - 1.0,
    })
}

fn write_line(out: &mut String, d: &Det, decimals: usize, trailing_space: bool, eol: &str) {
    out.push_str(&format!(
        "{} -1 -1 {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.*}{}{}",
        d.class,
        d.alpha,
        d.bbox.x1,
        d.bbox.y1,
        d.bbox.x2,
        d.bbox.y2,
        d.b.h,
        d.b.w,
        d.b.l,
        d.b.x,
        d.b.y,
        d.b.z,
        d.b.ry,
        decimals,
        d.score,
        if trailing_space { " " } else { "" },
        eol
    ));
}

fn class_of_detection(c: ObjectClass, k: &Knobs, rng: &mut Rng) -> Option<&'static str> {
    match c {
        ObjectClass::CAR => Some("Car"),
        // Neighbour classes detected as their evaluated class, sometimes.
        ObjectClass::VAN if rng.chance(0.3) => Some("Car"),
        ObjectClass::TRUCK if rng.chance(k.confusion) => Some("Car"),
        ObjectClass::PERSON_SITTING if rng.chance(0.5) => Some("Pedestrian"),
        ObjectClass::PEDESTRIAN if rng.chance(k.confusion) => Some("Cyclist"),
        ObjectClass::PEDESTRIAN => Some("Pedestrian"),
        ObjectClass::CYCLIST if rng.chance(k.confusion) => Some("Pedestrian"),
        ObjectClass::CYCLIST => Some("Cyclist"),
        _ => None,
    }
}

fn main() -> Result<(), String> {
    let args = Args::parse();
    let k = args.profile.knobs();
    let mut rng = Rng(args.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x5DEE_CE66);
    let ids: Vec<String> = std::fs::read_to_string(&args.split)
        .map_err(|e| format!("{}: {e}", args.split.display()))?
        .split_whitespace()
        .map(str::to_owned)
        .collect();
    if args.out.exists()
        && std::fs::read_dir(&args.out)
            .map_err(|e| e.to_string())?
            .next()
            .is_some()
    {
        return Err(format!("{}: exists and is not empty", args.out.display()));
    }
    std::fs::create_dir_all(&args.out).map_err(|e| e.to_string())?;
    let calib_dir = args.gt.parent().unwrap_or(Path::new(".")).join("calib");
    let (mut lines, mut files) = (0usize, 0usize);
    for id in &ids {
        let path = args.gt.join(format!("{id}.txt"));
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let labels = parse_labels(bytes, ScoreField::Optional);
        // Sizes only bound the jittered boxes; 1242x375 is the common size.
        let size = (1242u32, 375u32);
        let image = Rect::new(0.0, 0.0, size.0 as f64 - 1.0, size.1 as f64 - 1.0);
        let mut dets = Vec::new();
        for (_, l) in labels.objects() {
            let Some(class) = l.class else { continue };
            if class == ObjectClass::DONT_CARE {
                if rng.chance(k.in_dontcare) {
                    // A detection inside the region, with its own 3D box.
                    let r = l.bbox;
                    let inner = Rect::new(
                        r.x1 + 0.1 * r.width(),
                        r.y1 + 0.1 * r.height(),
                        r.x2 - 0.1 * r.width(),
                        r.y2 - 0.1 * r.height(),
                    );
                    dets.push(Det {
                        class: ["Car", "Pedestrian", "Cyclist"][(rng.uniform() * 3.0) as usize],
                        alpha: 0.0,
                        bbox: inner,
                        b: Box3d {
                            h: 1.5,
                            w: 1.6,
                            l: 3.9,
                            x: (r.x1 + r.x2 - 1242.0) / 2.0 * 40.0 / 720.0,
                            y: 1.7,
                            z: 40.0,
                            ry: 0.0,
                        },
                        score: rng.normal(1.0),
                    });
                }
                continue;
            }
            if args.profile == Profile::Exact {
                let name = match class {
                    ObjectClass::CAR => "Car",
                    ObjectClass::PEDESTRIAN => "Pedestrian",
                    ObjectClass::CYCLIST => "Cyclist",
                    _ => continue,
                };
                let mut b = l.box3d();
                b.x += args.shift;
                b.y += args.shift;
                b.z += args.shift;
                dets.push(Det {
                    class: name,
                    alpha: l.alpha,
                    bbox: l.bbox,
                    b,
                    score: 1.0,
                });
                continue;
            }
            let Some(name) = class_of_detection(class, &k, &mut rng) else {
                continue;
            };
            let p_miss = k.miss.0 + k.miss.1 * l.z.max(0.0) + k.miss.2 * l.occluded.max(0) as f64;
            if rng.chance(p_miss.min(0.95)) {
                continue;
            }
            let d = noisy(l, name, &k, &mut rng, image);
            let score = d.score;
            dets.push(d);
            if rng.chance(k.duplicate) {
                let mut dup = noisy(l, name, &k, &mut rng, image);
                dup.score = score - 1.0 - rng.uniform();
                dets.push(dup);
            }
        }
        if k.false_positives > 0.0 {
            let calib_path = calib_dir.join(format!("{id}.txt"));
            let calib_bytes =
                std::fs::read(&calib_path).map_err(|e| format!("{}: {e}", calib_path.display()))?;
            let camera = parse_calib(&calib_bytes)
                .0
                .and_then(|c| c.camera(Divisor::Homogeneous))
                .ok_or_else(|| format!("{}: no P2", calib_path.display()))?;
            for _ in 0..rng.poisson(k.false_positives) {
                if let Some(d) = random_false_positive(&mut rng, &camera, size) {
                    dets.push(d);
                }
            }
        }
        // Detectors write in score order or in no order at all.
        if rng.chance(0.5) {
            dets.sort_by(|a, b| b.score.total_cmp(&a.score));
        }
        if dets.is_empty() && args.omit_empty {
            continue;
        }
        let eol = if args.profile == Profile::Harsh && rng.chance(0.1) {
            "\r\n"
        } else {
            "\n"
        };
        let mut text = String::new();
        for d in &dets {
            write_line(&mut text, d, k.score_decimals, rng.chance(0.5), eol);
        }
        if dets.is_empty() || rng.chance(0.5) {
            text.push_str(eol);
        }
        let out = args.out.join(format!("{id}.txt"));
        std::fs::write(&out, text).map_err(|e| format!("{}: {e}", out.display()))?;
        lines += dets.len();
        files += 1;
    }
    eprintln!(
        "wrote {files} files, {lines} detections ({:?}, seed {}) to {}",
        args.profile,
        args.seed,
        args.out.display()
    );
    Ok(())
}
