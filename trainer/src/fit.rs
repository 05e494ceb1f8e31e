//! `kitti-train fit`: trains the network on a split's targets.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context as _};
use candle_core::{DType, Device};
use clap::Args;

use crate::data::{Augmenter, ImageCache, TargetSet};
use crate::device::device;
use crate::loss::{losses, DepthLoss, LossTerms};
use crate::model::{GeoMode, ModelConfig, Network};
use crate::nn::Builder;
use crate::optim::{geo_warmup, step_lr, Adam};
use crate::val::{ValScores, Validator};
use kitti_prep::eval::curve::RecallPoints;
use kitti_prep::io::{check_output, non_empty_dir, OutputKind};
use kitti_prep::rng::Rng;

/// Train the seed paper's geometry-guided network on the targets of one
/// split (`kitti-prep targets`).
///
/// Writes into RUN: log.csv (one row per step with every loss term, and the
/// validation AP where one was computed), loss.png (the terms against the
/// step), checkpoints/epoch_NNNN.safetensors, model.safetensors (the last
/// weights) and, with --val-split, best.safetensors (the weights with the
/// best Car 3D AP|R40 moderate).
#[derive(Debug, Clone, Args)]
pub struct FitArgs {
    /// Targets of one split: the DIR/SPLIT folder with manifest.json (or DIR
    /// itself when it holds only one split).
    #[arg(long, value_name = "DIR")]
    pub targets: PathBuf,

    /// Images the targets were built from: a folder of NNNNNN.png, or a
    /// dataset root with image_2/ or training/image_2/.
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,

    /// Run folder (created): log, plot and checkpoints. It may not be, lie
    /// inside or contain an input (the targets, the images, the labels and
    /// calibrations read); a folder that already holds files (an earlier
    /// run) is kept unless --force is given.
    #[arg(long, value_name = "RUN")]
    pub out: PathBuf,

    /// Train into an --out folder that already holds files (an earlier
    /// run's files there are replaced or left beside the new ones).
    #[arg(long)]
    pub force: bool,

    /// Passes over the split.
    #[arg(long, default_value_t = 140)]
    pub epochs: usize,

    /// Images per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,

    /// Initial learning rate of Adam.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.25e-4)]
    pub lr: f64,

    /// Epochs at which the learning rate is multiplied by 0.1.
    #[arg(
        long,
        value_name = "E,E",
        value_delimiter = ',',
        default_value = "90,120"
    )]
    pub lr_steps: Vec<usize>,

    /// L2 weight decay added to the gradients (Adam, not AdamW).
    #[arg(long, default_value_t = 1e-5)]
    pub weight_decay: f64,

    /// Depth branch: the geometry module with Eq. 1 (`full`), Eq. 3 (`v1`) or
    /// Eq. 2 (`v2`); `none` for no geometry module; `cat3d` feeds the raw
    /// 2D size, 3D offset, 3D size and heading predictions to its blocks.
    #[arg(long, value_enum, default_value_t = GeoMode::Full)]
    pub geo: GeoMode,

    /// Depth loss: the Laplacian aleatoric uncertainty L1 (`sqrt(2) / sigma
    /// |d - d*| + log sigma`), or plain L1 `|d - d*|` (the paper's baseline
    /// without uncertainty; the log sigma output is then left untrained).
    #[arg(long, value_enum, default_value_t = DepthLoss::Laplacian)]
    pub depth_loss: DepthLoss,

    /// Epochs over which the geometry features are ramped linearly from 0 to
    /// full weight (0: full weight from the start).
    #[arg(long, value_name = "EPOCHS", default_value_t = 5.0)]
    pub geo_warmup: f64,

    /// Channels of the first backbone stage (the stride-4 features and the
    /// heads have twice as many).
    #[arg(long, default_value_t = 32)]
    pub width: usize,

    /// Start from the weights of this checkpoint (kitti-train's, or one
    /// written by `python -m kitti_prep.train`) instead of a fresh
    /// initialisation: it must have this run's model configuration (--width,
    /// --geo, the targets' classes, mean sizes and resolution). Adam starts
    /// afresh and epochs count from 0.
    #[arg(long, value_name = "CKPT")]
    pub init: Option<PathBuf>,

    /// Seed of the weight initialisation and of the frame order.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0)]
    pub seed: u64,

    /// Write a checkpoint every N epochs (and after the last).
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub save_every: usize,

    /// Keep decoded input images in memory when they all fit in this many
    /// MiB (otherwise every step decodes its images).
    #[arg(long, value_name = "MIB", default_value_t = 2048)]
    pub cache_mib: usize,

    /// Read the images from this file of decoded images (`kitti-prep
    /// cache-images ROOT --split SPLIT --out FILE` for the targets' split)
    /// instead of decoding the PNGs: the same pixels, memory-mapped. Every
    /// frame is checked against its PNG under --images (size and
    /// modification time); a changed PNG stops the run.
    #[arg(long, value_name = "FILE")]
    pub image_cache: Option<PathBuf>,

    /// Stop after this many steps (for benchmarks and smoke tests).
    #[arg(long, value_name = "N")]
    pub max_steps: Option<usize>,

    /// Augment every training sample on the fly: MonoDLE's flip and crop
    /// (flip p = 0.5, crop p = 0.5 with scale in [0.6, 1.4] and shift up to
    /// 0.2 of the image), seeded by --seed, the frame and the epoch, and
    /// encoded by kitti-prep's library from the frame's labels and calib
    /// under the `geometric` convention (metric depth, the geometry module
    /// fed the calibration of the transformed image). On by default when
    /// the targets' split is train or trainval.
    #[arg(long, overrides_with = "no_augment")]
    pub augment: bool,

    /// Train on the targets as written, without augmentation.
    #[arg(long, overrides_with = "augment")]
    pub no_augment: bool,

    /// Dataset root the labels and calibs of the augmentation are read
    /// from (default: the root recorded in the targets' manifest).
    #[arg(long, value_name = "DIR")]
    pub labels: Option<PathBuf>,

    /// Validate while training: every --eval-every epochs (and after the
    /// last) run the network on this split's images (a name, read as
    /// ImageSets/NAME.txt of --val-root, or a file of ids), decode them as
    /// `predict` does and score them as `kitti-prep eval --classes Car`
    /// does, in process. Car 2D, BEV and 3D AP|R40 moderate (IoU 0.7) go
    /// into log.csv and loss.png; the weights with the best 3D one into
    /// best.safetensors.
    #[arg(long, value_name = "SPLIT")]
    pub val_split: Option<String>,

    /// Validate every N epochs (default: --save-every).
    #[arg(long, value_name = "N", requires = "val_split")]
    pub eval_every: Option<usize>,

    /// Dataset root of the validation images, calibs and labels (default:
    /// the root recorded in the targets' manifest).
    #[arg(long, value_name = "ROOT", requires = "val_split")]
    pub val_root: Option<PathBuf>,

    /// Ground-truth labels of the validation (default: the label_2 folder
    /// of --val-root).
    #[arg(long, value_name = "LABEL_DIR", requires = "val_split")]
    pub val_gt: Option<PathBuf>,

    /// Recall sampling of the validation AP, as `eval --recall-points`:
    /// `devkit` (what papers report) or `exact` (for small splits, where the
    /// devkit's sampling caps AP).
    #[arg(long, value_enum, default_value_t = RecallPoints::Devkit)]
    pub val_recall_points: RecallPoints,

    /// Run on the first CUDA GPU (needs a build with `--features cuda`).
    #[arg(long)]
    pub cuda: bool,
}

impl FitArgs {
    /// Whether samples are augmented: `--augment`, `--no-augment`, or by
    /// default for the train and trainval splits (written augmented
    /// targets are never augmented again).
    pub fn augments(&self, split: &str, written_augmented: bool) -> bool {
        !self.no_augment
            && !written_augmented
            && (self.augment || matches!(split, "train" | "trainval"))
    }
}

const LOG_COLUMNS: [&str; 16] = [
    "step",
    "epoch",
    "lr",
    "geo_weight",
    "total",
    "heatmap",
    "offset_2d",
    "size_2d",
    "offset_3d",
    "size_3d",
    "heading",
    "depth",
    "step_ms",
    ValScores::COLUMNS[0],
    ValScores::COLUMNS[1],
    ValScores::COLUMNS[2],
];

struct Row {
    step: usize,
    epoch: usize,
    lr: f64,
    geo_weight: f64,
    terms: LossTerms,
    ms: f64,
    /// The validation after this step, when one ran (the last step of an
    /// epoch).
    val: Option<ValScores>,
}

fn log_csv(rows: &[Row]) -> String {
    let mut s = LOG_COLUMNS.join(",");
    s.push('\n');
    for r in rows {
        let mut fields = vec![
            r.step.to_string(),
            r.epoch.to_string(),
            format!("{:e}", r.lr),
            format!("{:.4}", r.geo_weight),
            format!("{:.6}", r.terms.total()),
        ];
        fields.extend(r.terms.values().iter().map(|x| format!("{x:.6}")));
        fields.push(format!("{:.2}", r.ms));
        // Shortest round-trip form: the figures `eval --format json` prints.
        match &r.val {
            Some(v) => fields.extend(v.values().iter().map(|x| format!("{x}"))),
            None => fields.extend(std::iter::repeat(String::new()).take(3)),
        }
        s.push_str(&fields.join(","));
        s.push('\n');
    }
    s
}

fn write_outputs(args: &FitArgs, rows: &[Row], validating: bool) -> anyhow::Result<()> {
    let log = args.out.join("log.csv");
    kitti_prep::io::write_atomic(&log, log_csv(rows).as_bytes())
        .with_context(|| format!("{}: cannot write", log.display()))?;
    let mut series: Vec<(&str, Vec<f64>)> =
        vec![("total", rows.iter().map(|r| r.terms.total()).collect())];
    for (k, name) in LossTerms::NAMES.iter().enumerate() {
        series.push((name, rows.iter().map(|r| r.terms.values()[k]).collect()));
    }
    if validating {
        for (k, title) in ValScores::TITLES.iter().enumerate() {
            let values = rows
                .iter()
                .map(|r| r.val.map_or(f64::NAN, |v| v.values()[k]))
                .collect();
            series.push((title, values));
        }
    }
    crate::plot::loss_plot(&args.out.join("loss.png"), &series)
}

/// Every path `fit` reads: the targets (as given and the split folder),
/// the images (the dataset's label, calib and image folders when --images
/// is a dataset root), the dataset the augmentation reads, and the
/// validation's root, labels and split file.
fn fit_inputs(args: &FitArgs, set: &TargetSet) -> Vec<PathBuf> {
    let mut inputs = vec![args.targets.clone(), set.dir.clone()];
    let dataset =
        |root: &std::path::Path, inputs: &mut Vec<PathBuf>| match kitti_prep::kitti::Dataset::open(
            root,
        ) {
            Ok(ds) => inputs.extend([ds.label_dir, ds.calib_dir, ds.image_dir]),
            Err(_) => inputs.push(root.to_path_buf()),
        };
    dataset(&args.images, &mut inputs);
    dataset(
        args.labels.as_deref().unwrap_or(&set.manifest.root),
        &mut inputs,
    );
    if let Some(split) = &args.val_split {
        let root = args.val_root.clone().unwrap_or(set.manifest.root.clone());
        if let Ok(ds) = kitti_prep::kitti::Dataset::open(&root) {
            if let Ok(s) = ds.split(Some(split)) {
                inputs.extend(s.file);
            }
        }
        dataset(&root, &mut inputs);
        inputs.extend(args.val_gt.clone());
    }
    inputs.extend(args.image_cache.clone());
    inputs.extend(args.init.clone());
    inputs
}

/// Checks the flags that clap cannot.
fn check_args(args: &FitArgs) -> anyhow::Result<()> {
    if args.batch == 0 || args.epochs == 0 {
        bail!("--batch and --epochs must be at least 1");
    }
    if args.width == 0 {
        bail!("--width must be at least 1");
    }
    if args.save_every == 0 || args.eval_every == Some(0) {
        bail!("--save-every and --eval-every must be at least 1 (every N epochs)");
    }
    Ok(())
}

/// The validation of --val-split, which scores Car.
fn open_validator(args: &FitArgs, set: &TargetSet) -> anyhow::Result<Option<Validator>> {
    let Some(split) = &args.val_split else {
        return Ok(None);
    };
    if !set.manifest.classes.iter().any(|c| c == "Car") {
        bail!(
            "--val-split: the targets have no Car channel (classes {:?}); validation scores Car",
            set.manifest.classes
        );
    }
    let root = args.val_root.clone().unwrap_or(set.manifest.root.clone());
    Ok(Some(Validator::open(
        &root,
        split,
        args.val_gt.as_deref(),
        args.val_recall_points,
    )?))
}

fn progress_bar(total_steps: usize) -> indicatif::ProgressBar {
    let progress = indicatif::ProgressBar::new(total_steps as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} steps {elapsed}<{eta} {msg}",
        )
        .unwrap()
        .progress_chars("=> "),
    );
    progress.set_prefix("fit");
    progress
}

/// One training run: the data, the network and its optimiser, and what
/// has been logged so far.
struct Training<'a> {
    args: &'a FitArgs,
    set: TargetSet,
    validator: Option<Validator>,
    device: Device,
    config: ModelConfig,
    net: Network,
    store: std::rc::Rc<std::cell::RefCell<crate::nn::Store>>,
    opt: Adam,
    augmenter: Option<Augmenter>,
    cache: ImageCache,
    progress: indicatif::ProgressBar,
    rng: Rng,
    per_epoch: usize,
    total_steps: usize,
    rows: Vec<Row>,
    step: usize,
    /// Best Car 3D AP|R40 moderate so far and its epoch.
    best: Option<(f64, usize)>,
    best_path: PathBuf,
    ckpt_dir: PathBuf,
}

impl<'a> Training<'a> {
    fn open(args: &'a FitArgs) -> anyhow::Result<Self> {
        check_args(args)?;
        let mut set = TargetSet::open(&args.targets, &args.images)?;
        if let Some(path) = &args.image_cache {
            set.use_image_cache(path)
                .with_context(|| format!("--image-cache {}", path.display()))?;
        }
        let inputs = fit_inputs(args, &set);
        let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
        check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
        if non_empty_dir(&args.out) && !args.force {
            bail!(
                "--out {} already holds files (an earlier run?); it is kept (pass --force to train into it)",
                args.out.display()
            );
        }
        if set.is_empty() {
            bail!("{}: the split has no frames", set.dir.display());
        }
        let validator = open_validator(args, &set)?;
        let best_path = args.out.join("best.safetensors");
        if best_path.exists() {
            // A best checkpoint left by an earlier run in RUN is not this run's.
            std::fs::remove_file(&best_path)
                .with_context(|| format!("{}: cannot remove", best_path.display()))?;
        }
        let device = device(args.cuda)?;
        let config = ModelConfig {
            width: args.width,
            geo: args.geo,
            classes: set.manifest.classes.clone(),
            mean_sizes: set.mean_sizes.clone(),
            input: set.input,
            stride: set.stride,
        };
        let builder = Builder::new(args.seed, &device, DType::F32);
        let net = Network::new(&builder, config.clone())?;
        let store = builder.store.clone();
        if let Some(path) = &args.init {
            let (theirs, tensors) = crate::ckpt::load(path, &device)?;
            if theirs != config {
                bail!(
                    "--init {}: its model configuration {theirs:?} is not this run's {config:?}",
                    path.display()
                );
            }
            store
                .borrow()
                .load(&tensors)
                .with_context(|| format!("--init {}", path.display()))?;
        }
        let vars = store.borrow().params.values().cloned().collect();
        let opt = Adam::new(vars, args.lr, args.weight_decay)?;
        let ckpt_dir = args.out.join("checkpoints");
        std::fs::create_dir_all(&ckpt_dir)
            .with_context(|| format!("{}: cannot create", ckpt_dir.display()))?;

        let n = set.len();
        let per_epoch = n.div_ceil(args.batch);
        let total_steps = (per_epoch * args.epochs).min(args.max_steps.unwrap_or(usize::MAX));
        let augmenter = if args.augments(&set.manifest.split, set.manifest.augment.is_some()) {
            let root = args.labels.clone().unwrap_or(set.manifest.root.clone());
            Some(Augmenter::open(&set, &root, args.seed)?)
        } else {
            None
        };
        let frame_bytes = match &augmenter {
            // Decoded RGB, warped anew every epoch.
            Some(_) => 3 * set.largest_image_pixels(),
            None => 4 * 3 * set.input.0 as usize * set.input.1 as usize,
        };
        let cache = ImageCache::new(n, frame_bytes, args.cache_mib << 20);
        Ok(Training {
            args,
            set,
            validator,
            device,
            config,
            net,
            store,
            opt,
            augmenter,
            cache,
            progress: progress_bar(total_steps),
            rng: Rng::new(args.seed.wrapping_add(1)),
            per_epoch,
            total_steps,
            rows: Vec::new(),
            step: 0,
            best: None,
            best_path,
            ckpt_dir,
        })
    }

    /// The steps of one epoch; `false` when the step budget ran out in it
    /// (the run stops there, without this epoch's validation and
    /// checkpoint).
    fn train_epoch(&mut self, epoch: usize) -> anyhow::Result<bool> {
        let args = self.args;
        self.opt.lr = step_lr(args.lr, &args.lr_steps, epoch);
        let mut order: Vec<usize> = (0..self.set.len()).collect();
        self.rng.shuffle(&mut order);
        for (k, ids) in order.chunks(args.batch).enumerate() {
            if self.step >= self.total_steps {
                return Ok(false);
            }
            let t0 = Instant::now();
            let gw = geo_warmup(
                epoch as f64 + k as f64 / self.per_epoch as f64,
                args.geo_warmup,
            );
            let augment = self.augmenter.as_ref().map(|a| (a, epoch as u64));
            let (images, cams, targets) =
                self.set
                    .batch(ids, &self.cache, augment, &self.device, DType::F32)?;
            let out = self.net.forward(&images, &cams, gw, true)?;
            let (loss, terms) = losses(&out, &targets, args.depth_loss)?;
            if !terms.total().is_finite() {
                bail!("step {}: the loss is not finite ({terms:?})", self.step);
            }
            let grads = loss.backward()?;
            self.opt.step(&grads)?;
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            self.progress
                .set_message(format!("loss {:.3}", terms.total()));
            self.progress.inc(1);
            self.rows.push(Row {
                step: self.step,
                epoch,
                lr: self.opt.lr,
                geo_weight: gw,
                terms,
                ms,
                val: None,
            });
            self.step += 1;
        }
        Ok(true)
    }

    /// The validation after an epoch (every --eval-every epochs and after
    /// the last): its scores on the epoch's last row, best.safetensors when
    /// they are the best so far, and the log and plot.
    fn validate(&mut self, epoch: usize, last: bool) -> anyhow::Result<()> {
        let args = self.args;
        let Some(v) = &self.validator else {
            return Ok(());
        };
        let eval_every = args.eval_every.unwrap_or(args.save_every).max(1);
        if !((epoch + 1) % eval_every == 0 || last) {
            return Ok(());
        }
        let scores = v.evaluate(&self.net, &self.device)?;
        self.progress.suspend(|| {
            kitti_prep::errln!(
                "fit: epoch {} validation on {} frames: Car AP|R40 moderate 2D {:.2}, BEV {:.2}, 3D {:.2}",
                epoch + 1,
                v.len(),
                scores.car_2d,
                scores.car_bev,
                scores.car_3d
            )
        });
        if let Some(row) = self.rows.last_mut() {
            row.val = Some(scores);
        }
        // The first evaluation, then each strictly better one (a number
        // beats NaN, NaN beats nothing).
        let better = match self.best {
            None => true,
            Some((b, _)) => scores.car_3d > b || (b.is_nan() && !scores.car_3d.is_nan()),
        };
        if better {
            self.best = Some((scores.car_3d, epoch + 1));
            let meta = [
                ("epoch", (epoch + 1).to_string()),
                ("step", self.step.to_string()),
                ("val_split", v.split_name().to_string()),
                ("val_car_2d_r40_mod", scores.car_2d.to_string()),
                ("val_car_bev_r40_mod", scores.car_bev.to_string()),
                ("val_car_3d_r40_mod", scores.car_3d.to_string()),
            ];
            crate::ckpt::save(&self.best_path, &self.store.borrow(), &self.config, &meta)?;
        }
        write_outputs(args, &self.rows, true)
    }

    /// The checkpoint after an epoch (every --save-every epochs and after
    /// the last), with the log and plot.
    fn save_epoch(&self, epoch: usize, last: bool) -> anyhow::Result<()> {
        let args = self.args;
        if !((epoch + 1) % args.save_every.max(1) == 0 || last) {
            return Ok(());
        }
        let path = self
            .ckpt_dir
            .join(format!("epoch_{:04}.safetensors", epoch + 1));
        let meta = [
            ("epoch", (epoch + 1).to_string()),
            ("step", self.step.to_string()),
            ("split", self.set.manifest.split.clone()),
        ];
        crate::ckpt::save(&path, &self.store.borrow(), &self.config, &meta)?;
        write_outputs(args, &self.rows, self.validator.is_some())
    }

    /// model.safetensors, the last log and plot, and the summary lines.
    fn finish(self) -> anyhow::Result<()> {
        let args = self.args;
        let (rows, step) = (&self.rows, self.step);
        self.progress.finish_and_clear();
        // `split` lets `kitti-prep submit --trained-on` tell a train-only model.
        let meta = [
            ("step", step.to_string()),
            ("split", self.set.manifest.split.clone()),
        ];
        crate::ckpt::save(
            &args.out.join("model.safetensors"),
            &self.store.borrow(),
            &self.config,
            &meta,
        )?;
        write_outputs(args, rows, self.validator.is_some())?;
        if let Some((ap, epoch)) = self.best {
            kitti_prep::errln!(
                "fit: best Car 3D AP|R40 moderate {ap:.2} at epoch {epoch}, weights in {}",
                self.best_path.display()
            );
        }
        let timed: Vec<f64> = rows.iter().skip(1).map(|r| r.ms).collect();
        let mean_ms = if timed.is_empty() {
            rows.first().map(|r| r.ms).unwrap_or(0.0)
        } else {
            timed.iter().sum::<f64>() / timed.len() as f64
        };
        kitti_prep::errln!(
            "fit: {step} steps of {} {} images at {}x{}, total loss {:.4} -> {:.4}, {:.1} ms a step (after the first), weights in {}",
            args.batch.min(self.set.len()),
            if self.augmenter.is_some() { "augmented" } else { "plain" },
            self.set.input.0,
            self.set.input.1,
            rows.first().map(|r| r.terms.total()).unwrap_or(f64::NAN),
            rows.last().map(|r| r.terms.total()).unwrap_or(f64::NAN),
            mean_ms,
            args.out.join("model.safetensors").display()
        );
        Ok(())
    }
}

pub fn run(args: &FitArgs) -> anyhow::Result<()> {
    let mut t = Training::open(args)?;
    for epoch in 0..args.epochs {
        if !t.train_epoch(epoch)? {
            break;
        }
        let last = epoch + 1 == args.epochs || t.step >= t.total_steps;
        t.validate(epoch, last)?;
        t.save_epoch(epoch, last)?;
    }
    t.finish()
}
