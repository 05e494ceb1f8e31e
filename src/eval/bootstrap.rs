//! Run-to-run spread and frame-level bootstrap intervals of the figures.
//!
//! A bootstrap resample draws the split's frames with replacement, as many
//! as there are: frame `f` is drawn `w_f` times (its multiplicity, often 0,
//! 1 or 2). Evaluating the resample is evaluating the frame list with each
//! frame repeated `w_f` times. Nothing of a frame's own matching depends on
//! the other frames, so [`Resampler`] computes it once: per class,
//! difficulty, overlap kind and IoU threshold, pass 1's true-positive
//! scores of every frame, and pass 2's counts of every frame for each set
//! of its detections a threshold can leave active. A resample then only
//! repeats pass-1 scores `w_f` times, picks its recall thresholds and adds
//! each frame's counts `w_f` times: no overlap is computed again.
//!
//! The resamples come from [`Rng`] (SplitMix64) seeded with the user's seed, drawn
//! in sequence before any is evaluated, so a seed gives the same resamples,
//! and the same figures to the bit, whatever the number of threads.
//!
//! Intervals are percentile intervals: the 2.5th and 97.5th percentiles of a
//! figure over the resamples, by [`quantile`]'s rule.

use rayon::prelude::*;

use super::curve::Counts;
use super::matching::{count_at_threshold, true_positive_scores};
use super::*;
use crate::rng::Rng;

/// The frame multiplicities of `n` bootstrap resamples of `frames` frames:
/// `out[r][f]` is how many of resample `r`'s `frames` draws (with
/// replacement) took frame `f`. All drawn in order from one generator.
pub fn resample_weights(frames: usize, n: usize, seed: u64) -> Vec<Vec<u32>> {
    let mut rng = Rng::from_state(seed);
    (0..n).map(|_| draw_weights(&mut rng, frames)).collect()
}

/// The next resample's multiplicities from `rng`.
fn draw_weights(rng: &mut Rng, frames: usize) -> Vec<u32> {
    let mut w = vec![0u32; frames];
    for _ in 0..frames {
        w[rng.below(frames as u64) as usize] += 1;
    }
    w
}

/// Resamples drawn and evaluated together: the multiplicities of at most
/// this many are held at once, whatever `n` is.
const RESAMPLES_PER_CHUNK: usize = 256;

/// The `p`-th quantile (`0 <= p <= 1`) of `sorted` (ascending, not empty)
/// by linear interpolation between order statistics: at position
/// `h = (n - 1) p`, `x[floor h] + (h - floor h) (x[floor h + 1] - x[floor h])`.
/// This is numpy's default (`method="linear"`, Hyndman and Fan's type 7).
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    assert!(!sorted.is_empty(), "quantile of nothing");
    let h = (sorted.len() - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// A two-sided interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

/// The 95% percentile interval of `values` (2.5th and 97.5th percentiles).
pub fn percentile_interval(values: &[f64]) -> Interval {
    let mut v = values.to_vec();
    v.sort_unstable_by(f64::total_cmp);
    Interval {
        lo: quantile(&v, 0.025),
        hi: quantile(&v, 0.975),
    }
}

/// Mean, sample standard deviation (divided by n - 1; 0 for one value),
/// minimum and maximum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

pub fn spread(values: &[f64]) -> Spread {
    assert!(!values.is_empty(), "spread of nothing");
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let std = if values.len() > 1 {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    Spread {
        mean,
        std,
        min: values.iter().copied().fold(f64::INFINITY, f64::min),
        max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Per figure, `f` of the values of every source, `None` where some
/// source has no value (AOS without orientations).
pub fn per_figure<T>(sources: &[Vec<Option<f64>>], f: impl Fn(&[f64]) -> T) -> Vec<Option<T>> {
    let n = sources.first().map_or(0, Vec::len);
    (0..n)
        .map(|k| {
            let v: Option<Vec<f64>> = sources.iter().map(|s| s[k]).collect();
            v.map(|v| f(&v))
        })
        .collect()
}

/// One reported figure: the AP (AOS for [`Metric::Aos`]) of a class (its
/// index in the evaluation), metric, IoU index, sampling and difficulty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FigureKey {
    pub class: usize,
    pub metric: Metric,
    pub iou: usize,
    pub sampling: Sampling,
    pub difficulty: Difficulty,
}

impl Evaluation {
    /// Every figure's key: by class, metric, IoU, sampling, difficulty.
    pub fn figure_keys(&self) -> Vec<FigureKey> {
        let mut out = Vec::new();
        for (class, c) in self.classes.iter().enumerate() {
            for metric in Metric::ALL {
                for iou in 0..c.spec.ious.len() {
                    for sampling in Sampling::ALL {
                        for difficulty in Difficulty::ALL {
                            out.push(FigureKey {
                                class,
                                metric,
                                iou,
                                sampling,
                                difficulty,
                            });
                        }
                    }
                }
            }
        }
        out
    }

    pub fn figure(&self, k: &FigureKey) -> Option<f64> {
        self.classes[k.class].ap(k.metric, k.iou, k.difficulty, k.sampling)
    }

    /// Every figure, in the order of [`Evaluation::figure_keys`].
    pub fn figures(&self) -> Vec<Option<f64>> {
        self.figure_keys().iter().map(|k| self.figure(k)).collect()
    }
}

/// Where one frame's entries sit in a [`Job`]'s flat arrays.
#[derive(Debug, Clone, Copy)]
struct FrameSteps {
    /// The frame's index in the evaluated frames.
    frame: usize,
    /// Its objects that count towards recall.
    n_valid: u64,
    /// Scores of its never-matched normal-size detections.
    never: (usize, usize),
    /// Scores of its other detections, highest first; its counts with the
    /// first `a` of them active are `levels[levels_at + a]`.
    sorted: (usize, usize),
    levels_at: usize,
}

/// Pass 1 and pass 2 of every frame for one slice, overlap kind and IoU.
struct Job {
    slice: usize,
    /// The 2D overlap, which carries the orientation score.
    image: bool,
    /// Pass 1's true-positive scores, highest first, with the index of
    /// their frame in `frames`.
    pass1: Vec<(f64, usize)>,
    frames: Vec<FrameSteps>,
    never: Vec<f64>,
    sorted: Vec<f64>,
    levels: Vec<Counts>,
}

impl Job {
    fn new(slice: &Slice, slice_index: usize, kind: OverlapKind, min_overlap: f64) -> Job {
        let image = kind == OverlapKind::Image;
        let mut job = Job {
            slice: slice_index,
            image,
            pass1: Vec::new(),
            frames: Vec::with_capacity(slice.spans.len()),
            never: Vec::new(),
            sorted: Vec::new(),
            levels: Vec::new(),
        };
        let mut assigned = Vec::new();
        let mut scores = Vec::new();
        let mut never = Vec::new();
        let mut sub = SubView::default();
        for (i, span) in slice.spans.iter().enumerate() {
            let full = slice.view(span, kind);
            scores.clear();
            true_positive_scores(&full, min_overlap, &mut assigned, &mut scores);
            job.pass1.extend(scores.iter().map(|&s| (s, i)));
            sub.select(&full, min_overlap);
            sub.never_matched_scores(&full, &mut never);
            let view = sub.view(&full);
            let never_at = job.never.len();
            job.never.extend_from_slice(&never);
            let sorted_at = job.sorted.len();
            job.sorted.extend_from_slice(view.det_score);
            let sorted = &mut job.sorted[sorted_at..];
            sorted.sort_unstable_by(|a, b| b.total_cmp(a));
            let levels_at = job.levels.len();
            // With nothing active every object that counts is a miss.
            job.levels.push(Counts {
                fn_: view.n_valid_gt() as u64,
                ..Counts::default()
            });
            let m = sorted.len();
            for a in 1..=m {
                // Only the counts of whole groups of tied scores are ever
                // asked for: a threshold lets all of a group in at once.
                let c = if a == m || sorted[a] < sorted[a - 1] {
                    count_at_threshold(&view, min_overlap, sorted[a - 1], image, &mut assigned)
                } else {
                    Counts::default()
                };
                job.levels.push(c);
            }
            job.frames.push(FrameSteps {
                frame: span.frame,
                n_valid: full.n_valid_gt() as u64,
                never: (never_at, job.never.len()),
                sorted: (sorted_at, job.sorted.len()),
                levels_at,
            });
        }
        job.pass1.sort_by(|a, b| b.0.total_cmp(&a.0));
        job
    }

    /// Both curves for the frames taken `weights[f]` times each.
    fn curves(&self, weights: &[u32], orientation: bool, options: Options) -> [Curve; 2] {
        let mut scores = Vec::with_capacity(self.pass1.len());
        for &(s, i) in &self.pass1 {
            let w = weights[self.frames[i].frame];
            scores.extend(std::iter::repeat(s).take(w as usize));
        }
        let n_valid: u64 = self
            .frames
            .iter()
            .map(|f| u64::from(weights[f.frame]) * f.n_valid)
            .sum();
        let orientation = orientation && self.image;
        curves_from(&mut scores, n_valid as usize, orientation, options, |t| {
            let mut tally = Tally::new(t.len());
            for f in &self.frames {
                let never = &self.never[f.never.0..f.never.1];
                let sorted = &self.sorted[f.sorted.0..f.sorted.1];
                let levels = &self.levels[f.levels_at..];
                // Repeated frame by frame, as the repeated frame list would
                // be counted, so even the float sums agree to the bit.
                for _ in 0..weights[f.frame] {
                    tally.add_frame(t, never, sorted, |_, active| {
                        let mut c = levels[active];
                        if !orientation {
                            c.similarity = 0.0;
                        }
                        c
                    });
                }
            }
            tally.totals()
        })
    }
}

/// One option set's jobs.
struct RunTables {
    options: Options,
    jobs: Vec<Job>,
    /// Per slice, per frame index: its objects that count.
    slice_frames: Vec<Vec<(usize, u64)>>,
}

/// What a resample needs of one result set, computed once (see the module
/// documentation): evaluates the frames with any multiplicities.
pub struct Resampler {
    classes: Vec<ClassSpec>,
    n_frames: usize,
    /// Per frame: some detection has no orientation (alpha = -10).
    no_orientation: Vec<bool>,
    /// Per class, per frame: its detections of the class.
    detections: Vec<Vec<u64>>,
    runs: Vec<RunTables>,
}

impl Resampler {
    /// For [`evaluate_each`]`(frames, classes, runs)` under resampling.
    pub fn new(frames: &[Frame], classes: &[ClassSpec], runs: &[Options]) -> Resampler {
        let prepared: Vec<Prepared> = frames.par_iter().map(|f| prepare(f, classes)).collect();
        let runs = runs
            .iter()
            .map(|&options| {
                let slices = build_slices(frames, &prepared, classes, options);
                let jobs = curve_jobs(classes)
                    .par_iter()
                    .map(|&(s, kind, iou)| Job::new(&slices[s], s, kind, classes[s / 3].ious[iou]))
                    .collect();
                let slice_frames = slices
                    .iter()
                    .map(|sl| {
                        sl.spans
                            .iter()
                            .map(|sp| {
                                let valid = sl.gt_ignored[sp.gt.0..sp.gt.1].iter().filter(|&&i| !i);
                                (sp.frame, valid.count() as u64)
                            })
                            .collect()
                    })
                    .collect();
                RunTables {
                    options,
                    jobs,
                    slice_frames,
                }
            })
            .collect();
        Resampler {
            classes: classes.to_vec(),
            n_frames: frames.len(),
            no_orientation: frames
                .iter()
                .map(|f| f.detections.iter().any(|d| d.alpha == -10.0))
                .collect(),
            detections: classes
                .iter()
                .map(|spec| {
                    frames
                        .iter()
                        .map(|f| {
                            let n = f.detections.iter().filter(|d| d.class == Some(spec.class));
                            n.count() as u64
                        })
                        .collect()
                })
                .collect(),
            runs,
        }
    }

    pub fn n_frames(&self) -> usize {
        self.n_frames
    }

    /// The evaluations (one per option set) of the frame list in which
    /// frame `f` appears `weights[f]` times, in frame order: equal to
    /// [`evaluate_each`] of that list.
    pub fn evaluate_weighted(&self, weights: &[u32]) -> Vec<Evaluation> {
        assert_eq!(weights.len(), self.n_frames, "one weight per frame");
        let orientation_valid = !weights
            .iter()
            .zip(&self.no_orientation)
            .any(|(&w, &bad)| w > 0 && bad);
        let weighted = |per_frame: &mut dyn Iterator<Item = (usize, u64)>| -> u64 {
            per_frame.map(|(f, n)| u64::from(weights[f]) * n).sum()
        };
        let n_detections: Vec<usize> = self
            .detections
            .iter()
            .map(|d| weighted(&mut d.iter().copied().enumerate()) as usize)
            .collect();
        let jobs = curve_jobs(&self.classes);
        self.runs
            .iter()
            .map(|run| {
                let mut curves: Vec<Option<[Curve; 2]>> = run
                    .jobs
                    .iter()
                    .map(|j| Some(j.curves(weights, orientation_valid, run.options)))
                    .collect();
                debug_assert!(run.jobs.iter().zip(&jobs).all(|(j, k)| j.slice == k.0));
                let n_valid: Vec<usize> = run
                    .slice_frames
                    .iter()
                    .map(|s| weighted(&mut s.iter().copied()) as usize)
                    .collect();
                assemble(
                    &self.classes,
                    &jobs,
                    &mut curves,
                    |s| n_valid[s],
                    &n_detections,
                    Evaluation {
                        frames: weights.iter().map(|&w| w as usize).sum(),
                        options: run.options,
                        orientation_valid,
                        classes: Vec::new(),
                    },
                )
            })
            .collect()
    }

    /// Every figure of every option set, one after the other.
    fn figures(&self, weights: &[u32]) -> Vec<Option<f64>> {
        self.evaluate_weighted(weights)
            .iter()
            .flat_map(Evaluation::figures)
            .collect()
    }
}

/// The paired bootstrap of two result sets on the same resamples.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired {
    /// Per figure: second minus first on the frames as they are.
    pub diff: Vec<Option<f64>>,
    /// Per figure: the 95% percentile interval of the resamples'
    /// differences (second minus first, each resample's frames for both).
    pub ci95: Vec<Option<Interval>>,
    /// Per figure: the share of resamples where the second scores strictly
    /// higher than the first.
    pub p_second_better: Vec<Option<f64>>,
}

/// The bootstrap of one or more result sets on the same frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Bootstrap {
    pub n: usize,
    pub seed: u64,
    /// Per result set, per figure (every option set's figures one after
    /// the other, each in [`Evaluation::figure_keys`] order): the 95%
    /// percentile interval.
    pub ci95: Vec<Vec<Option<Interval>>>,
    /// With exactly two result sets.
    pub paired: Option<Paired>,
}

/// `n` resamples (seeded with `seed`) of the frames of `sets` (which must
/// all have the same frames), each set evaluated on every resample.
pub fn bootstrap(sets: &[Resampler], n: usize, seed: u64) -> Bootstrap {
    assert!(n > 0, "at least one resample");
    let frames = sets.first().map_or(0, Resampler::n_frames);
    assert!(sets.iter().all(|s| s.n_frames() == frames), "same frames");
    // The resamples are drawn in order from one generator, a chunk at a
    // time, and each chunk is evaluated before the next is drawn: memory
    // holds the multiplicities of one chunk (not n x frames) and, per set
    // and figure, the n values the percentiles need (NaN: no value).
    let mut rng = Rng::from_state(seed);
    let mut columns: Vec<Vec<Vec<f64>>> = vec![Vec::new(); sets.len()];
    let mut done = 0;
    while done < n {
        let m = (n - done).min(RESAMPLES_PER_CHUNK);
        let weights: Vec<Vec<u32>> = (0..m).map(|_| draw_weights(&mut rng, frames)).collect();
        let chunk: Vec<Vec<Vec<Option<f64>>>> = weights
            .par_iter()
            .map(|w| sets.iter().map(|s| s.figures(w)).collect())
            .collect();
        for resample in chunk {
            for (set, figures) in columns.iter_mut().zip(resample) {
                if set.is_empty() {
                    *set = vec![Vec::with_capacity(n); figures.len()];
                }
                for (column, v) in set.iter_mut().zip(figures) {
                    column.push(v.unwrap_or(f64::NAN));
                }
            }
        }
        done += m;
    }
    // A figure some resample has no value of has no interval.
    let interval =
        |column: &[f64]| (!column.iter().any(|v| v.is_nan())).then(|| percentile_interval(column));
    let ci95 = columns
        .iter()
        .map(|set| set.iter().map(|c| interval(c)).collect())
        .collect();
    let paired = (sets.len() == 2).then(|| {
        let ones = vec![1u32; frames];
        let observed: Vec<Vec<Option<f64>>> = sets.iter().map(|s| s.figures(&ones)).collect();
        let diff = observed[0]
            .iter()
            .zip(&observed[1])
            .map(|(x, y)| Some(y.as_ref()? - x.as_ref()?))
            .collect();
        let diffs: Vec<Vec<f64>> = columns[0]
            .iter()
            .zip(&columns[1])
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| y - x).collect())
            .collect();
        Paired {
            diff,
            ci95: diffs.iter().map(|d| interval(d)).collect(),
            p_second_better: diffs
                .iter()
                .map(|d| {
                    (!d.iter().any(|v| v.is_nan()))
                        .then(|| d.iter().filter(|&&x| x > 0.0).count() as f64 / d.len() as f64)
                })
                .collect(),
        }
    });
    Bootstrap {
        n,
        seed,
        ci95,
        paired,
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{as_detection, car_gt, random_frames, specs};
    use super::*;
    use crate::geometry::Rect;

    /// The option sets the weighted evaluation must agree under.
    fn option_sets() -> Vec<Options> {
        let base = Options::default();
        vec![
            base,
            Options {
                recall_points: RecallPoints::Exact,
                ..base
            },
            Options {
                r11: R11Source::ElevenStepVariant,
                ..base
            },
            Options {
                depth: Some(DepthRange {
                    lo: 10.0,
                    hi: 30.0,
                    filter_detections: true,
                }),
                ..base
            },
            Options {
                difficulty: DifficultyRules::None,
                ..base
            },
        ]
    }

    /// The frame list with frame `f` repeated `w[f]` times, in frame order.
    fn repeated(frames: &[Frame], w: &[u32]) -> Vec<Frame> {
        frames
            .iter()
            .zip(w)
            .flat_map(|(f, &n)| std::iter::repeat(f.clone()).take(n as usize))
            .collect()
    }

    #[test]
    fn weights_of_one_give_exactly_evaluate() {
        let frames = random_frames(&mut Rng::from_state(5), 300);
        let classes = specs();
        let runs = option_sets();
        let r = Resampler::new(&frames, &classes, &runs);
        let ones = vec![1; frames.len()];
        assert_eq!(
            r.evaluate_weighted(&ones),
            evaluate_each(&frames, &classes, &runs)
        );
    }

    #[test]
    fn weights_equal_the_repeated_frame_list() {
        let frames = random_frames(&mut Rng::from_state(11), 200);
        let classes = specs();
        let runs = option_sets();
        let r = Resampler::new(&frames, &classes, &runs);
        let mut rng = Rng::from_state(3);
        for _ in 0..3 {
            let w: Vec<u32> = (0..frames.len())
                .map(|_| (rng.uniform() * 3.2) as u32)
                .collect();
            let got = r.evaluate_weighted(&w);
            assert_eq!(got, evaluate_each(&repeated(&frames, &w), &classes, &runs));
            // Not a trivial case: the figures moved.
            assert_ne!(
                got[0].figures(),
                evaluate(&frames, &classes, runs[0]).figures()
            );
        }
    }

    /// Two frames by hand: frame 0 a found car (score 0.9) and a false
    /// positive (0.95), frame 1 a missed car and a detection without
    /// orientation (alpha = -10). Weights (2, 0) are frame 0 twice: AOS
    /// comes back, and the counts double.
    #[test]
    fn hand_built_weights_double_a_frame_and_drop_one() {
        let box_at = |u: f64| Rect::new(u, 180.0, u + 80.0, 240.0);
        let found = car_gt(0.0, 20.0, box_at(100.0));
        let missed = car_gt(5.0, 25.0, box_at(600.0));
        let mut fp = as_detection(&car_gt(-6.0, 15.0, box_at(900.0)), 0.95);
        fp.bbox = box_at(1000.0);
        let mut no_alpha = as_detection(&car_gt(-6.0, 40.0, box_at(300.0)), 0.7);
        no_alpha.alpha = -10.0;
        let frames = vec![
            Frame {
                ground_truth: vec![found.clone()],
                detections: vec![as_detection(&found, 0.9), fp],
            },
            Frame {
                ground_truth: vec![missed],
                detections: vec![no_alpha],
            },
        ];
        let classes = vec![ClassSpec::of(ObjectClass::CAR).unwrap()];
        let runs = [Options::default()];
        let r = Resampler::new(&frames, &classes, &runs);
        for w in [[2, 0], [0, 3], [1, 1], [3, 2]] {
            assert_eq!(
                r.evaluate_weighted(&w),
                evaluate_each(&repeated(&frames, &w), &classes, &runs),
                "{w:?}"
            );
        }
        let doubled = &r.evaluate_weighted(&[2, 0])[0];
        assert!(doubled.orientation_valid);
        assert!(!evaluate(&frames, &classes, runs[0]).orientation_valid);
        let c = &doubled.classes[0];
        let curve = c
            .curve(Metric::TwoD, 0, Difficulty::Easy, Sampling::R40)
            .unwrap();
        let last = curve.counts.last().unwrap();
        assert_eq!((last.tp, last.fp, last.fn_), (2, 2, 0));
        assert_eq!((doubled.frames, c.n_detections, c.n_objects[0]), (2, 4, 2));
    }

    #[test]
    fn resamples_draw_every_frame_count_with_replacement() {
        let w = resample_weights(17, 5, 1);
        assert!(w.iter().all(|r| r.iter().sum::<u32>() == 17));
        assert_ne!(w[0], w[1]);
    }

    #[test]
    fn seeded_bootstraps_are_reproducible_whatever_the_threads() {
        let frames = random_frames(&mut Rng::from_state(21), 150);
        let classes = specs();
        let runs = [Options::default()];
        let sets = [
            Resampler::new(&frames, &classes, &runs),
            Resampler::new(
                &random_frames(&mut Rng::from_state(22), 150),
                &classes,
                &runs,
            ),
        ];
        let on_threads = |threads: usize, seed: u64| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| bootstrap(&sets, 40, seed))
        };
        let a = on_threads(1, 7);
        assert_eq!(a, on_threads(3, 7));
        assert_ne!(a.ci95, on_threads(2, 8).ci95);
        let paired = a.paired.as_ref().unwrap();
        assert_eq!(paired.diff.len(), a.ci95[0].len());
        // Some interval is not a single point.
        assert!(a.ci95[0].iter().flatten().any(|i| i.hi > i.lo));
    }

    #[test]
    fn quantiles_follow_the_linear_rule_by_hand() {
        let v = [1.0, 2.0, 3.0, 4.0];
        // h = 3 * 0.025 = 0.075: 1 + 0.075 * (2 - 1).
        assert!((quantile(&v, 0.025) - 1.075).abs() < 1e-12);
        // h = 3 * 0.975 = 2.925: 3 + 0.925 * (4 - 3).
        assert!((quantile(&v, 0.975) - 3.925).abs() < 1e-12);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert_eq!(quantile(&[5.0], 0.3), 5.0);
        // 41 values 0, 10, ..., 400 in any order: h = 40 * 0.025 = 1 and
        // 40 * 0.975 = 39 fall on order statistics.
        let mut tens: Vec<f64> = (0..41).map(|k| ((k * 17) % 41) as f64 * 10.0).collect();
        tens.reverse();
        let i = percentile_interval(&tens);
        assert!(
            (i.lo - 10.0).abs() < 1e-9 && (i.hi - 390.0).abs() < 1e-9,
            "{i:?}"
        );
        let s = spread(&v);
        assert_eq!((s.mean, s.min, s.max), (2.5, 1.0, 4.0));
        // Sample variance: (2.25 + 0.25 + 0.25 + 2.25) / 3.
        assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(spread(&[3.0]).std, 0.0);
    }

    /// A run against itself: every difference is 0 and never better; a
    /// run that finds every car against one that finds none: the second
    /// is better on every resample.
    #[test]
    fn paired_differences_by_hand() {
        let frames = super::super::tests::perfectly_detected_frames(4, 80, |_| 1.0);
        let blind: Vec<Frame> = frames
            .iter()
            .map(|f| Frame {
                ground_truth: f.ground_truth.clone(),
                detections: Vec::new(),
            })
            .collect();
        let classes = vec![ClassSpec::of(ObjectClass::CAR).unwrap()];
        let runs = [Options::default()];
        let same = [
            Resampler::new(&frames, &classes, &runs),
            Resampler::new(&frames, &classes, &runs),
        ];
        let b = bootstrap(&same, 30, 1);
        let p = b.paired.unwrap();
        for k in 0..p.diff.len() {
            assert_eq!(p.diff[k], Some(0.0));
            assert_eq!(p.ci95[k], Some(Interval { lo: 0.0, hi: 0.0 }));
            assert_eq!(p.p_second_better[k], Some(0.0));
        }
        let better = [
            Resampler::new(&blind, &classes, &runs),
            Resampler::new(&frames, &classes, &runs),
        ];
        let b = bootstrap(&better, 30, 1);
        let keys = evaluate(&frames, &classes, runs[0]).figure_keys();
        let k = keys
            .iter()
            .position(|k| {
                k.metric == Metric::ThreeD
                    && k.iou == 0
                    && k.sampling == Sampling::R40
                    && k.difficulty == Difficulty::Moderate
            })
            .unwrap();
        let p = b.paired.unwrap();
        assert!(p.diff[k].unwrap() > 50.0, "{:?}", p.diff[k]);
        assert_eq!(p.p_second_better[k], Some(1.0));
        assert!(p.ci95[k].unwrap().lo > 0.0);
    }
}
