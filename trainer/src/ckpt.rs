//! Checkpoints: one safetensors file with every parameter and running
//! statistic, and the model configuration as JSON in the file's metadata
//! (key `kitti-train/config`), so `predict` needs nothing else, and the
//! format's version (key `kitti-train/format`, docs/formats.md).

use std::collections::HashMap;
use std::path::Path;

use anyhow::Context as _;
use candle_core::{Device, Tensor};

use crate::model::ModelConfig;
use crate::nn::Store;

pub const CONFIG_KEY: &str = "kitti-train/config";
/// The metadata key of the checkpoint format's version; files written
/// before it existed have none and still load.
pub const FORMAT_KEY: &str = "kitti-train/format";
/// The checkpoint format's version (docs/formats.md, "Format versions").
pub const FORMAT: &str = "kitti-train/checkpoint/1";

/// Writes the checkpoint atomically.
pub fn save(
    path: &Path,
    store: &Store,
    config: &ModelConfig,
    extra: &[(&str, String)],
) -> anyhow::Result<()> {
    let tensors = store.named_tensors();
    let mut meta = HashMap::new();
    meta.insert(
        CONFIG_KEY.to_string(),
        serde_json::to_string(config).context("cannot serialise the model configuration")?,
    );
    meta.insert(FORMAT_KEY.to_string(), FORMAT.to_string());
    for (k, v) in extra {
        meta.insert(format!("kitti-train/{k}"), v.clone());
    }
    let views: Vec<(&str, &Tensor)> = tensors.iter().map(|(k, t)| (k.as_str(), t)).collect();
    let bytes = safetensors::tensor::serialize(views, Some(meta))
        .with_context(|| format!("{}: cannot serialise the tensors", path.display()))?;
    let bytes = with_sorted_metadata(bytes)
        .with_context(|| format!("{}: cannot serialise the tensors", path.display()))?;
    kitti_prep::io::write_atomic(path, &bytes)
        .with_context(|| format!("{}: cannot write", path.display()))
}

/// The file with its header's keys in sorted order: safetensors writes
/// the metadata map in hash order, which differs from run to run, so the
/// same weights would give different bytes. The header is JSON after an
/// 8-byte little-endian length, padded with spaces to a multiple of 8;
/// readers find tensors by name and offsets, never by position.
fn with_sorted_metadata(bytes: Vec<u8>) -> anyhow::Result<Vec<u8>> {
    use serde_json::{Map, Value};
    let len = u64::from_le_bytes(bytes[..8].try_into()?) as usize;
    let header: Map<String, Value> = serde_json::from_slice(&bytes[8..8 + len])?;
    let sorted = |m: Map<String, Value>| -> Map<String, Value> {
        let mut entries: Vec<(String, Value)> = m.into_iter().collect();
        entries.sort_by(|a, b| a.0.cmp(&b.0));
        entries.into_iter().collect()
    };
    let header: Map<String, Value> = sorted(header)
        .into_iter()
        .map(|(k, v)| match v {
            Value::Object(m) if k == "__metadata__" => (k, Value::Object(sorted(m))),
            v => (k, v),
        })
        .collect();
    let mut text = serde_json::to_vec(&Value::Object(header))?;
    text.resize(text.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - len);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + len..]);
    Ok(out)
}

/// Reads a checkpoint: the model configuration and every tensor.
pub fn load(
    path: &Path,
    device: &Device,
) -> anyhow::Result<(ModelConfig, HashMap<String, Tensor>)> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
        .with_context(|| format!("{}: not a safetensors file", path.display()))?;
    let text = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(CONFIG_KEY))
        .with_context(|| {
            format!(
                "{}: no {CONFIG_KEY} metadata (not a kitti-train checkpoint)",
                path.display()
            )
        })?;
    let config: ModelConfig =
        serde_json::from_str(text).with_context(|| format!("{}: {CONFIG_KEY}", path.display()))?;
    let tensors = candle_core::safetensors::load_buffer(&bytes, device)
        .with_context(|| format!("{}: cannot read the tensors", path.display()))?;
    Ok((config, tensors))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{GeoMode, Network};
    use crate::nn::Builder;
    use candle_core::DType;

    /// The metadata map is written in hash order by safetensors: two saves
    /// of the same weights must still give the same bytes.
    #[test]
    fn the_same_weights_give_the_same_bytes() {
        let config = ModelConfig {
            width: 2,
            geo: GeoMode::Cat3d,
            classes: vec!["Car".into()],
            mean_sizes: vec![[1.5, 1.6, 3.9]],
            input: (64, 32),
            stride: 4,
        };
        let a = Builder::new(1, &Device::Cpu, DType::F32);
        Network::new(&a, config.clone()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let extra = [("epoch", "3".to_string()), ("split", "train".to_string())];
        let files: Vec<Vec<u8>> = (0..8)
            .map(|k| {
                let path = dir.path().join(format!("m{k}.safetensors"));
                save(&path, &a.store.borrow(), &config, &extra).unwrap();
                std::fs::read(&path).unwrap()
            })
            .collect();
        assert!(files.iter().all(|f| f == &files[0]));
        let (back, _) = load(&dir.path().join("m0.safetensors"), &Device::Cpu).unwrap();
        assert_eq!(back, config);
    }

    #[test]
    fn a_checkpoint_round_trips_weights_statistics_and_config() {
        let config = ModelConfig {
            width: 2,
            geo: GeoMode::Cat3d,
            classes: vec!["Car".into()],
            mean_sizes: vec![[1.5, 1.6, 3.9]],
            input: (64, 32),
            stride: 4,
        };
        let dev = Device::Cpu;
        let a = Builder::new(1, &dev, DType::F32);
        Network::new(&a, config.clone()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        save(&path, &a.store.borrow(), &config, &[("epoch", "3".into())]).unwrap();
        let (back, tensors) = load(&path, &dev).unwrap();
        assert_eq!(back, config);
        // A network from another seed takes the saved values.
        let b = Builder::new(2, &dev, DType::F32);
        Network::new(&b, back).unwrap();
        b.store.borrow().load(&tensors).unwrap();
        let (sa, sb) = (a.store.borrow(), b.store.borrow());
        assert_eq!(sa.params.len() + sa.buffers.len(), tensors.len());
        for (name, var) in sa.params.iter().chain(sa.buffers.iter()) {
            let other = sb
                .params
                .get(name)
                .or_else(|| sb.buffers.get(name))
                .unwrap();
            let d: f32 = (var.as_tensor() - other.as_tensor())
                .unwrap()
                .abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar()
                .unwrap();
            assert_eq!(d, 0.0, "{name}");
        }
        // A file without the config is refused with its name.
        let bare = dir.path().join("bare.safetensors");
        candle_core::safetensors::save(&tensors, &bare).unwrap();
        let err = format!("{:#}", load(&bare, &dev).unwrap_err());
        assert!(err.contains("bare.safetensors"), "{err}");
    }
}
