//! End-to-end checks of [`evaluate`] on small hand-made frames.

use super::*;
use curve::R11Source;

pub(super) fn car_gt(x: f64, z: f64, bbox: Rect) -> GroundTruth {
    GroundTruth {
        class: ObjectClass::CAR,
        lidar_points: None,
        bbox,
        alpha: 0.3,
        truncation: 0.0,
        occlusion: 0,
        box3d: Box3d {
            h: 1.5,
            w: 1.6,
            l: 3.9,
            x,
            y: 1.7,
            z,
            ry: 0.2,
        },
    }
}

pub(super) fn as_detection(g: &GroundTruth, score: f64) -> Detection {
    Detection {
        class: Some(g.class),
        bbox: g.bbox,
        alpha: g.alpha,
        box3d: g.box3d,
        score,
    }
}

pub(super) fn specs() -> Vec<ClassSpec> {
    crate::kitti::profile::DatasetProfile::kitti()
        .evaluated_classes()
        .iter()
        .map(|&c| ClassSpec::of(c).unwrap())
        .collect()
}

pub(super) use crate::rng::Rng;

/// Frames of random objects of the three classes (and some Vans,
/// Person_sitting and DontCare), 2D boxes loosely tied to the 3D position.
pub(super) fn random_frames(rng: &mut Rng, n: usize) -> Vec<Frame> {
    let classes = [
        ObjectClass::CAR,
        ObjectClass::CAR,
        ObjectClass::PEDESTRIAN,
        ObjectClass::CYCLIST,
        ObjectClass::VAN,
        ObjectClass::PERSON_SITTING,
        ObjectClass::DONT_CARE,
    ];
    (0..n)
        .map(|_| {
            let k = (rng.uniform() * 8.0) as usize;
            let ground_truth = (0..k)
                .map(|_| {
                    let class = classes[(rng.uniform() * classes.len() as f64) as usize];
                    let z = rng.range(5.0, 60.0);
                    let x = rng.range(-15.0, 15.0);
                    let u = 600.0 + 700.0 * x / z;
                    let h = 700.0 * 1.6 / z;
                    GroundTruth {
                        class,
                        lidar_points: None,
                        bbox: Rect::new(u - h, 180.0, u + h, 180.0 + h),
                        alpha: rng.range(-3.0, 3.0),
                        truncation: if rng.uniform() < 0.5 {
                            0.0
                        } else {
                            rng.range(0.0, 0.6)
                        },
                        occlusion: if rng.uniform() < 0.5 {
                            0
                        } else {
                            (rng.uniform() * 3.5) as i32
                        },
                        box3d: Box3d {
                            h: rng.range(1.4, 1.8),
                            w: rng.range(0.6, 1.8),
                            l: rng.range(0.8, 4.5),
                            x,
                            y: rng.range(1.4, 1.9),
                            z,
                            ry: rng.range(-3.1, 3.1),
                        },
                    }
                })
                .collect::<Vec<_>>();
            let mut detections: Vec<Detection> = Vec::new();
            for g in &ground_truth {
                if g.class == ObjectClass::DONT_CARE || rng.uniform() >= 0.8 {
                    continue;
                }
                detections.push({
                    let mut d = as_detection(g, (rng.uniform() * 20.0).round() / 4.0);
                    let s = 0.05 * g.box3d.z / 10.0;
                    d.box3d.x += rng.range(-s, s);
                    d.box3d.z += rng.range(-3.0 * s, 3.0 * s);
                    d.box3d.ry += rng.range(-0.3, 0.3);
                    d.bbox.x1 += rng.range(-4.0, 4.0);
                    d.bbox.y2 += rng.range(-4.0, 4.0);
                    d.alpha += rng.range(-0.5, 0.5);
                    if rng.uniform() < 0.1 {
                        d.class = Some(ObjectClass::PEDESTRIAN);
                    }
                    d
                });
            }
            for _ in 0..(rng.uniform() * 3.0) as usize {
                let z = rng.range(5.0, 60.0);
                let x = rng.range(-15.0, 15.0);
                let u = 600.0 + 700.0 * x / z;
                let h = 700.0 * 1.6 / z;
                detections.push(Detection {
                    class: Some(classes[(rng.uniform() * 4.0) as usize]),
                    bbox: Rect::new(u - h, 180.0, u + h, 180.0 + h),
                    alpha: 0.0,
                    box3d: Box3d {
                        h: 1.5,
                        w: 1.6,
                        l: 3.9,
                        x,
                        y: 1.7,
                        z,
                        ry: 0.0,
                    },
                    score: rng.range(-2.0, 3.0),
                });
            }
            Frame {
                ground_truth,
                detections,
            }
        })
        .collect()
}

/// Like [`random_frames`] but with the objects of a frame side by side, so
/// that no two overlap in the image or in the bird's-eye view (as in real
/// labels, where overlapping objects are rare).
fn separated_frames(rng: &mut Rng, n: usize) -> Vec<Frame> {
    random_frames(rng, n)
        .into_iter()
        .map(|mut f| {
            for (k, g) in f.ground_truth.iter_mut().enumerate() {
                let left = 10.0 + 170.0 * k as f64;
                let h = g.bbox.height();
                g.bbox = Rect::new(left, 180.0, left + 150.0, 180.0 + h);
                g.box3d.x = -21.0 + 6.0 * k as f64;
            }
            f
        })
        .collect()
}

/// `n` separated random frames whose objects (DontCare aside) are detected
/// with their own boxes, the k-th object of a frame with score `score(k)`.
pub(super) fn perfectly_detected_frames(
    seed: u64,
    n: usize,
    score: impl Fn(usize) -> f64,
) -> Vec<Frame> {
    separated_frames(&mut Rng::from_state(seed), n)
        .into_iter()
        .map(|f| {
            let detections = f
                .ground_truth
                .iter()
                .filter(|g| g.class != ObjectClass::DONT_CARE)
                .enumerate()
                .map(|(k, g)| as_detection(g, score(k)))
                .collect();
            Frame {
                ground_truth: f.ground_truth,
                detections,
            }
        })
        .collect()
}

#[test]
fn ground_truth_as_detections_gives_100_everywhere() {
    let frames = perfectly_detected_frames(7, 1500, |_| 1.0);
    let e = evaluate(&frames, &specs(), Options::default());
    assert!(e.orientation_valid);
    for c in &e.classes {
        // Over 40 objects each, so that all 41 recall steps are reached.
        assert!(c.n_objects.iter().all(|&n| n > 60), "{:?}", c.n_objects);
        for m in Metric::ALL {
            for iou in 0..2 {
                for d in Difficulty::ALL {
                    for s in Sampling::ALL {
                        let ap = c.ap(m, iou, d, s).unwrap();
                        assert!(
                            (ap - 100.0).abs() < 1e-9,
                            "{:?} {:?} iou {iou} {:?} {:?}: {ap}",
                            c.spec.class,
                            m,
                            d,
                            s
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn missing_half_the_objects_halves_recall() {
    // 80 frames with one easy car each; the detector finds the first 40
    // with a perfect box.
    let frames: Vec<Frame> = (0..80)
        .map(|i| {
            let g = car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 600.0, 230.0));
            let detections = if i < 40 {
                vec![as_detection(&g, 1.0 + i as f64)]
            } else {
                vec![]
            };
            Frame {
                ground_truth: vec![g],
                detections,
            }
        })
        .collect();
    let e = evaluate(&frames, &specs()[..1], Options::default());
    let c = &e.classes[0];
    assert_eq!(c.n_objects, [80, 80, 80]);
    // Precision is 1 up to recall 0.5: R40 counts the 20 steps 0.025..0.5.
    let r40 = c
        .ap(Metric::ThreeD, 0, Difficulty::Moderate, Sampling::R40)
        .unwrap();
    assert!((r40 - 50.0).abs() < 1e-9, "{r40}");
    // R11 counts the steps 0, 0.1, ..., 0.5: 6 of 11.
    let r11 = c
        .ap(Metric::ThreeD, 0, Difficulty::Moderate, Sampling::R11)
        .unwrap();
    assert!((r11 - 600.0 / 11.0).abs() < 1e-9, "{r11}");
}

#[test]
fn false_positives_lower_precision_by_hand() {
    // 80 frames, each one car found (score 2) plus one false positive far
    // away. Scored below the true positives (1) the false positives are
    // never above a threshold: AP 100. Scored above them (3) they halve
    // precision at every step: AP 50.
    let build = |fp_score: f64| -> Vec<Frame> {
        (0..80)
            .map(|_| {
                let g = car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 600.0, 230.0));
                let far = car_gt(-8.0, 40.0, Rect::new(100.0, 170.0, 150.0, 220.0));
                let fp = as_detection(&far, fp_score);
                Frame {
                    detections: vec![as_detection(&g, 2.0), fp],
                    ground_truth: vec![g],
                }
            })
            .collect()
    };
    let low = evaluate(&build(1.0), &specs()[..1], Options::default());
    let high = evaluate(&build(3.0), &specs()[..1], Options::default());
    for m in [Metric::TwoD, Metric::Bev, Metric::ThreeD] {
        let a = low.classes[0]
            .ap(m, 0, Difficulty::Easy, Sampling::R40)
            .unwrap();
        let b = high.classes[0]
            .ap(m, 0, Difficulty::Easy, Sampling::R40)
            .unwrap();
        assert!((a - 100.0).abs() < 1e-9, "{m:?} {a}");
        assert!((b - 50.0).abs() < 1e-9, "{m:?} {b}");
    }
    // AOS with exact alphas equals AP.
    let aos = high.classes[0]
        .ap(Metric::Aos, 0, Difficulty::Easy, Sampling::R40)
        .unwrap();
    assert!((aos - 50.0).abs() < 1e-9);
}

#[test]
fn vans_and_dontcare_are_neither_hits_nor_false_positives() {
    let frames: Vec<Frame> = (0..80)
        .map(|_| {
            let g = car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 600.0, 230.0));
            let mut van = car_gt(-5.0, 30.0, Rect::new(200.0, 170.0, 280.0, 230.0));
            van.class = ObjectClass::VAN;
            // DontCare lines carry the -1 / -1000 / -10 sentinels.
            let mut dc = car_gt(0.0, 0.0, Rect::new(900.0, 170.0, 1000.0, 230.0));
            dc.class = ObjectClass::DONT_CARE;
            dc.box3d = Box3d {
                h: -1.0,
                w: -1.0,
                l: -1.0,
                x: -1000.0,
                y: -1000.0,
                z: -1000.0,
                ry: -10.0,
            };
            // A Car detection on the Van.
            let mut on_van = as_detection(&van, 9.0);
            on_van.class = Some(ObjectClass::CAR);
            let mut in_dc = as_detection(&g, 5.0);
            in_dc.bbox = Rect::new(910.0, 175.0, 990.0, 225.0);
            in_dc.box3d.x = 10.0;
            Frame {
                detections: vec![as_detection(&g, 2.0), on_van, in_dc],
                ground_truth: vec![g, van, dc],
            }
        })
        .collect();
    let e = evaluate(&frames, &specs()[..1], Options::default());
    let c = &e.classes[0];
    // 2D: the detections on the van and in the DontCare region are ignored.
    for d in Difficulty::ALL {
        let ap = c.ap(Metric::TwoD, 0, d, Sampling::R40).unwrap();
        assert!((ap - 100.0).abs() < 1e-9, "{d:?} {ap}");
    }
    // BEV / 3D: DontCare regions have no 3D box, so the detection inside
    // the region is a false positive there (scored above the true one).
    let bev = c
        .ap(Metric::Bev, 0, Difficulty::Easy, Sampling::R40)
        .unwrap();
    assert!((bev - 50.0).abs() < 1e-9, "{bev}");
}

#[test]
fn alpha_minus_ten_disables_orientation() {
    let frames: Vec<Frame> = (0..80)
        .map(|i| {
            let g = car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 600.0, 230.0));
            let mut d = as_detection(&g, 1.0);
            if i == 3 {
                d.alpha = -10.0;
            }
            Frame {
                ground_truth: vec![g],
                detections: vec![d],
            }
        })
        .collect();
    let e = evaluate(&frames, &specs(), Options::default());
    assert!(!e.orientation_valid);
    let c = &e.classes[0];
    assert_eq!(c.ap(Metric::Aos, 0, Difficulty::Easy, Sampling::R40), None);
    let ap = c
        .ap(Metric::TwoD, 0, Difficulty::Easy, Sampling::R40)
        .unwrap();
    assert!((ap - 100.0).abs() < 1e-9, "{ap}");
}

/// The grouped counting in `Slice::count_all` must equal counting every
/// threshold on its own.
#[test]
fn grouped_counting_equals_counting_each_threshold() {
    let mut rng = Rng::from_state(42);
    let frames = random_frames(&mut rng, 400);
    let classes = specs();
    let prepared: Vec<Prepared> = frames.iter().map(|f| prepare(f, &classes)).collect();
    let mut checked = 0;
    for spec in &classes {
        for d in Difficulty::ALL {
            let slice = Slice::build(&frames, &prepared, spec, d, None, DifficultyRules::Kitti);
            for kind in OverlapKind::ALL {
                // The devkit's thresholds, and every score (what
                // `RecallPoints::Exact` counts at: long runs of thresholds).
                let mut scores: Vec<f64> = slice.det_score.clone();
                let devkit = recall_thresholds(&mut scores, slice.n_valid, 41);
                let mut every = slice.det_score.clone();
                every.sort_unstable_by(|a, b| b.total_cmp(a));
                every.dedup();
                for thresholds in [devkit, every] {
                    let grouped = slice.count_all(kind, spec.ious[1], &thresholds, true);
                    let mut assigned = Vec::new();
                    for (k, &t) in thresholds.iter().enumerate() {
                        let mut sum = Counts::default();
                        for span in &slice.spans {
                            let c = count_at_threshold(
                                &slice.view(span, kind),
                                spec.ious[1],
                                t,
                                true,
                                &mut assigned,
                            );
                            sum.tp += c.tp;
                            sum.fp += c.fp;
                            sum.fn_ += c.fn_;
                            sum.similarity += c.similarity;
                        }
                        let g = grouped[k];
                        assert_eq!(
                            (g.tp, g.fp, g.fn_),
                            (sum.tp, sum.fp, sum.fn_),
                            "threshold {k}"
                        );
                        assert!((g.similarity - sum.similarity).abs() < 1e-9);
                        checked += 1;
                    }
                }
            }
        }
    }
    assert!(checked > 5000, "{checked}");
}

#[test]
fn small_detections_of_other_classes_take_part_in_the_devkit_way() {
    // An easy car (45 px) detected twice with the same 3D box: as a Car
    // (score 1, same 2D box) and as a 30 px Pedestrian (score 5). At easy
    // (40 px) the Pedestrian detection is too small, which makes it an
    // ignored detection of *any* class: in BEV it takes the car in the first
    // pass (higher score) and no true positive is left. At moderate (25 px)
    // it is just a Pedestrian and plays no part. In 2D its box overlaps the
    // car by 1/3 only, so the Car detection is the match at both levels.
    let frames: Vec<Frame> = (0..80)
        .map(|_| {
            let g = car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 560.0, 215.0));
            let mut ped = as_detection(&g, 5.0);
            ped.class = Some(ObjectClass::PEDESTRIAN);
            ped.bbox = Rect::new(500.0, 170.0, 530.0, 200.0);
            Frame {
                detections: vec![as_detection(&g, 1.0), ped],
                ground_truth: vec![g],
            }
        })
        .collect();
    let e = evaluate(&frames, &specs()[..1], Options::default());
    let c = &e.classes[0];
    assert_eq!(c.n_objects, [80, 80, 80]);
    let ap = |m: Metric, d: Difficulty| c.ap(m, 0, d, Sampling::R40).unwrap();
    assert_eq!(ap(Metric::Bev, Difficulty::Easy), 0.0);
    assert!((ap(Metric::Bev, Difficulty::Moderate) - 100.0).abs() < 1e-9);
    assert!((ap(Metric::TwoD, Difficulty::Easy) - 100.0).abs() < 1e-9);
    assert!((ap(Metric::TwoD, Difficulty::Moderate) - 100.0).abs() < 1e-9);
}

#[test]
fn r11_from_every_fourth_r40_step_loses_the_unreached_last_step() {
    // 80 objects, 76 found with distinct scores and no false positive:
    // recall stops at 0.95. The devkit's 11-step sampling gives the last
    // true positive the step at recall 1 (precision 1): 100. Steps 0, 4,
    // ..., 40 of the 41-step curve leave step 40 (recall 1) at 0: 1000/11.
    let frames: Vec<Frame> = (0..80)
        .map(|i| {
            let g = car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 600.0, 230.0));
            let detections = if i < 76 {
                vec![as_detection(&g, 100.0 - i as f64)]
            } else {
                vec![]
            };
            Frame {
                ground_truth: vec![g],
                detections,
            }
        })
        .collect();
    let devkit = evaluate(
        &frames,
        &specs()[..1],
        Options {
            r11: R11Source::ElevenStepVariant,
            ..Options::default()
        },
    );
    // The default is the devkit's own: steps of the 41-step curve.
    let steps = evaluate(&frames, &specs()[..1], Options::default());
    let ap = |e: &Evaluation, s| {
        e.classes[0]
            .ap(Metric::ThreeD, 0, Difficulty::Easy, s)
            .unwrap()
    };
    assert!((ap(&devkit, Sampling::R11) - 100.0).abs() < 1e-9);
    assert!((ap(&steps, Sampling::R11) - 1000.0 / 11.0).abs() < 1e-9);
    // R40 is the same either way: steps 0.025 .. 0.95, 38 of 40.
    assert_eq!(ap(&devkit, Sampling::R40), ap(&steps, Sampling::R40));
    assert!((ap(&devkit, Sampling::R40) - 95.0).abs() < 1e-9);
    let c = steps.classes[0]
        .curve(Metric::TwoD, 0, Difficulty::Easy, Sampling::R11)
        .unwrap();
    assert_eq!((c.precision.len(), c.thresholds.len()), (11, 10));
}

fn exact() -> Options {
    Options {
        recall_points: RecallPoints::Exact,
        ..Options::default()
    }
}

#[test]
fn exact_recall_points_are_not_capped_by_three_objects() {
    // Three easy cars, each found with its own box and no false positive.
    // The devkit's sampling stops after three thresholds: AP|R40 averages
    // steps 1 and 2 only (2 of 40 = 5); AP|R11, the steps 0, 4, ..., 40 of
    // that curve, only step 0 (1 of 11). The 11-step variant has its own
    // three thresholds: steps 0..2 (3 of 11).
    // Read off the whole curve, precision is 1 up to recall 1: 100.
    let frames: Vec<Frame> = (0..3)
        .map(|i| {
            let g = car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 600.0, 230.0));
            Frame {
                detections: vec![as_detection(&g, 1.0 + i as f64)],
                ground_truth: vec![g],
            }
        })
        .collect();
    let ap = |o: Options, s: Sampling| {
        evaluate(&frames, &specs()[..1], o).classes[0]
            .ap(Metric::TwoD, 0, Difficulty::Easy, s)
            .unwrap()
    };
    assert!((ap(Options::default(), Sampling::R40) - 5.0).abs() < 1e-9);
    assert!((ap(Options::default(), Sampling::R11) - 100.0 / 11.0).abs() < 1e-9);
    let variant = Options {
        r11: R11Source::ElevenStepVariant,
        ..Options::default()
    };
    assert!((ap(variant, Sampling::R11) - 300.0 / 11.0).abs() < 1e-9);
    assert!((ap(exact(), Sampling::R40) - 100.0).abs() < 1e-9);
    assert!((ap(exact(), Sampling::R11) - 100.0).abs() < 1e-9);
}

#[test]
fn exact_recall_points_by_hand() {
    // Four easy cars in four frames. Detections by score: 0.9 hit, 0.8
    // false, 0.7 hit, 0.6 false, 0.5 hit; the fourth car is missed. At the
    // three true-positive thresholds (recall, precision) is (1/4, 1),
    // (1/2, 2/3), (3/4, 3/5). AP|R40: steps 1-10 take 1, 11-20 take 2/3,
    // 21-30 take 3/5, 31-40 nothing: (10 + 20/3 + 6) / 40. AP|R11: steps
    // 0-2 take 1, 3-5 take 2/3, 6-7 take 3/5: (3 + 2 + 1.2) / 11.
    let gt = || car_gt(1.0, 20.0, Rect::new(500.0, 170.0, 600.0, 230.0));
    let miss = |score: f64| {
        let mut d = as_detection(&gt(), score);
        d.bbox = Rect::new(100.0, 170.0, 200.0, 230.0);
        d.box3d.x = -12.0;
        d
    };
    let frames = vec![
        Frame {
            ground_truth: vec![gt()],
            detections: vec![as_detection(&gt(), 0.9), miss(0.8)],
        },
        Frame {
            ground_truth: vec![gt()],
            detections: vec![as_detection(&gt(), 0.7), miss(0.6)],
        },
        Frame {
            ground_truth: vec![gt()],
            detections: vec![as_detection(&gt(), 0.5)],
        },
        Frame {
            ground_truth: vec![gt()],
            detections: vec![],
        },
    ];
    let e = evaluate(&frames, &specs()[..1], exact());
    let c = &e.classes[0];
    for m in [Metric::TwoD, Metric::Bev, Metric::ThreeD] {
        let r40 = c.ap(m, 0, Difficulty::Easy, Sampling::R40).unwrap();
        let r11 = c.ap(m, 0, Difficulty::Easy, Sampling::R11).unwrap();
        assert!(
            (r40 - (10.0 + 20.0 / 3.0 + 6.0) / 40.0 * 100.0).abs() < 1e-9,
            "{m:?} {r40}"
        );
        assert!((r11 - 6.2 / 11.0 * 100.0).abs() < 1e-9, "{m:?} {r11}");
    }
    // Each step keeps the first threshold that reaches it, with its counts.
    let curve = c
        .curve(Metric::TwoD, 0, Difficulty::Easy, Sampling::R40)
        .unwrap();
    assert_eq!(curve.thresholds.len(), 31);
    assert_eq!((curve.thresholds[10], curve.thresholds[11]), (0.9, 0.7));
    assert_eq!(curve.thresholds[30], 0.5);
    assert_eq!((curve.counts[30].tp, curve.counts[30].fp), (3, 2));
}

#[test]
fn exact_recall_points_give_100_for_perfect_detections() {
    // Perfect detections with over 60 objects per class: both samplings
    // reach every step with precision 1.
    let frames = perfectly_detected_frames(7, 600, |k| 1.0 + k as f64);
    let e = evaluate(&frames, &specs(), exact());
    for c in &e.classes {
        for d in Difficulty::ALL {
            for s in Sampling::ALL {
                let ap = c.ap(Metric::ThreeD, 0, d, s).unwrap();
                assert!(
                    (ap - 100.0).abs() < 1e-9,
                    "{:?} {d:?} {s:?}: {ap}",
                    c.spec.class
                );
            }
        }
    }
}

/// The depth-bin rule by hand, with exact recall points so that a single
/// object reads as 100 or 0. Two easy cars, at z = 10 and z = 40, in
/// separate frames; the one at 40 is found with a box far off (a false
/// positive at the far car's place) and the near one exactly.
#[test]
fn depth_bins_ignore_ground_truth_outside_and_optionally_detections() {
    let near = car_gt(1.0, 10.0, Rect::new(500.0, 150.0, 620.0, 260.0));
    let far = car_gt(1.0, 40.0, Rect::new(600.0, 170.0, 640.0, 215.0));
    let mut wrong = as_detection(&far, 0.9);
    wrong.bbox = Rect::new(100.0, 170.0, 140.0, 215.0);
    wrong.box3d.x = -30.0;
    let frames = vec![
        Frame {
            ground_truth: vec![near.clone()],
            detections: vec![as_detection(&near, 0.5)],
        },
        Frame {
            ground_truth: vec![far.clone()],
            detections: vec![wrong, as_detection(&far, 0.8)],
        },
    ];
    let bin = |lo, hi, filter_detections| Options {
        recall_points: RecallPoints::Exact,
        depth: Some(DepthRange {
            lo,
            hi,
            filter_detections,
        }),
        ..Options::default()
    };
    let runs = [
        bin(0.0, 15.0, false),
        bin(0.0, 15.0, true),
        bin(30.0, 60.0, false),
    ];
    let e = evaluate_each(&frames, &specs()[..1], &runs);
    let ap = |e: &Evaluation| {
        e.classes[0]
            .ap(Metric::TwoD, 0, Difficulty::Easy, Sampling::R40)
            .unwrap()
    };
    // (0, 15]: the far car is ignored and so is its correct detection, but
    // the wrong box (score 0.9, matching nothing) stays a false positive:
    // precision 1/2 at the only recall.
    assert_eq!(e[0].classes[0].n_objects[0], 1);
    assert!((ap(&e[0]) - 50.0).abs() < 1e-9, "{}", ap(&e[0]));
    // With the detections filtered (CLOCs), the far boxes are gone: 100.
    assert!((ap(&e[1]) - 100.0).abs() < 1e-9, "{}", ap(&e[1]));
    // (30, 60]: the near car and its detection are out of the way; the
    // far car is found after one false positive: precision 1/2.
    assert!((ap(&e[2]) - 50.0).abs() < 1e-9, "{}", ap(&e[2]));
    // The bin edges: z = 15 is in (0, 15], not in (15, 30].
    let r = DepthRange {
        lo: 0.0,
        hi: 15.0,
        filter_detections: false,
    };
    assert!(r.contains(15.0) && !r.contains(0.0));
}

/// The labels as their own detections give 100 in every bin, difficulty,
/// metric and IoU, whichever side the bin filters.
#[test]
fn labels_as_predictions_give_100_in_every_depth_bin() {
    let mut rng = Rng::from_state(7);
    let frames: Vec<Frame> = (0..40)
        .map(|i| {
            let z = 5.0 + 55.0 * rng.uniform();
            let x = -5.0 + 10.0 * rng.uniform();
            let h = 3000.0 / z;
            let u = 600.0 + 700.0 * x / z;
            let g = car_gt(
                x,
                z,
                Rect::new(u - h, 180.0 - h / 2.0, u + h, 180.0 + h / 2.0),
            );
            Frame {
                detections: vec![as_detection(&g, 1.0 + i as f64)],
                ground_truth: vec![g],
            }
        })
        .collect();
    let runs: Vec<Options> = [(0.0, 15.0), (15.0, 30.0), (30.0, 60.0)]
        .into_iter()
        .flat_map(|(lo, hi)| {
            [false, true].map(|filter_detections| Options {
                recall_points: RecallPoints::Exact,
                depth: Some(DepthRange {
                    lo,
                    hi,
                    filter_detections,
                }),
                ..Options::default()
            })
        })
        .collect();
    for e in evaluate_each(&frames, &specs()[..1], &runs) {
        for m in [Metric::TwoD, Metric::Bev, Metric::ThreeD] {
            for iou in 0..2 {
                for d in Difficulty::ALL {
                    if e.classes[0].n_objects[d.index()] == 0 {
                        continue;
                    }
                    for s in [Sampling::R40, Sampling::R11] {
                        let ap = e.classes[0].ap(m, iou, d, s).unwrap();
                        assert!(
                            (ap - 100.0).abs() < 1e-9,
                            "{:?} {m:?} {d:?}: {ap}",
                            e.options.depth
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn reusing_the_2d_curves_equals_recomputing_them_when_only_3d_boxes_change() {
    // Random scores and 3D boxes moved and resized: the 2D boxes, scores
    // and alphas stay, so every curve of the shortcut is the full one's.
    let mut rng = Rng::from_state(11);
    let plain = perfectly_detected_frames(5, 300, |k| 1.0 - 0.1 * k as f64);
    let moved: Vec<Frame> = plain
        .iter()
        .map(|f| {
            let mut f = f.clone();
            for d in &mut f.detections {
                d.box3d.z *= rng.range(0.9, 1.1);
                d.box3d.h *= rng.range(0.85, 1.15);
            }
            f
        })
        .collect();
    let runs = [
        Options::default(),
        Options {
            depth: Some(DepthRange {
                lo: 0.0,
                hi: 30.0,
                filter_detections: false,
            }),
            ..Options::default()
        },
    ];
    let before = evaluate_each(&plain, &specs(), &runs);
    let full = evaluate_each(&moved, &specs(), &runs);
    let shortcut = evaluate_each_3d_changed(&moved, &specs(), &runs, &before);
    assert_eq!(shortcut, full);
    // And the 3D curves did change: the shortcut is not the plain run.
    assert_ne!(shortcut, before);
}
