//! Named tensors and the safetensors files that hold them.
//!
//! Why safetensors: the format is a JSON header plus raw little-endian arrays, readable from
//! Python (`safetensors.torch.load_file`) for cross-checks, and it cannot execute code. The
//! `__metadata__` map holds exactly one key, [`METADATA_KEY`], because the safetensors crate
//! writes that map in hash order: with one key the file bytes are a pure function of the
//! contents. What the value says (a format tag, a config) is the caller's.

use crate::error::NnError;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;

/// The metadata key every pushbench safetensors file uses.
pub const METADATA_KEY: &str = "pushbench";

/// A named parameter (or optimizer) tensor, row-major `f32`, named by path (`hidden0/weight`).
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    /// Path within the network (`hidden0/weight`, `out/bias`).
    pub name: String,
    /// Shape (torch convention: weight `[out, in]`, bias `[out]`).
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

/// Collects tensors and writes one safetensors file.
#[derive(Debug, Default)]
pub struct TensorWriter {
    entries: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
}

impl TensorWriter {
    /// An `f32` tensor.
    pub fn f32(&mut self, name: impl Into<String>, shape: Vec<usize>, data: &[f32]) {
        let bytes = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.entries.push((name.into(), Dtype::F32, shape, bytes));
    }

    /// A `u32` tensor.
    pub fn u32(&mut self, name: impl Into<String>, shape: Vec<usize>, data: &[u32]) {
        let bytes = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.entries.push((name.into(), Dtype::U32, shape, bytes));
    }

    /// A `u8` tensor.
    pub fn u8(&mut self, name: impl Into<String>, shape: Vec<usize>, data: &[u8]) {
        self.entries.push((name.into(), Dtype::U8, shape, data.to_vec()));
    }

    /// Each tensor under `prefix` + its name.
    pub fn named(&mut self, prefix: &str, tensors: &[NamedTensor]) {
        for t in tensors {
            self.f32(format!("{prefix}{}", t.name), t.shape.clone(), &t.data);
        }
    }

    /// The file, with `metadata_json` as the `pushbench` metadata value.
    pub fn finish(self, metadata_json: String) -> Result<Vec<u8>, NnError> {
        let views = self
            .entries
            .iter()
            .map(|(name, dtype, shape, bytes)| {
                Ok((name.clone(), TensorView::new(*dtype, shape.clone(), bytes)?))
            })
            .collect::<Result<Vec<_>, NnError>>()?;
        let meta = HashMap::from([(METADATA_KEY.to_string(), metadata_json)]);
        Ok(safetensors::serialize(views, Some(meta))?)
    }
}

/// Reads typed tensors from a safetensors buffer with errors naming the tensor.
#[derive(Debug)]
pub struct TensorReader<'a> {
    file: SafeTensors<'a>,
    metadata: String,
}

impl<'a> TensorReader<'a> {
    /// Opens a file (it must have the `pushbench` metadata key).
    pub fn open(bytes: &'a [u8]) -> Result<Self, NnError> {
        let (_, header) = SafeTensors::read_metadata(bytes)?;
        let metadata = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .cloned()
            .ok_or_else(|| NnError::Metadata(format!("no `{METADATA_KEY}` key in __metadata__")))?;
        Ok(Self { file: SafeTensors::deserialize(bytes)?, metadata })
    }

    /// The `pushbench` metadata value.
    pub fn metadata(&self) -> &str {
        &self.metadata
    }

    fn view(&self, name: &str, dtype: Dtype, shape: Option<&[usize]>) -> Result<TensorView<'a>, NnError> {
        let view = self.file.tensor(name).map_err(|_| NnError::MissingTensor(name.to_string()))?;
        let shape_ok = shape.is_none_or(|s| view.shape() == s);
        if view.dtype() != dtype || !shape_ok {
            let expected = match shape {
                Some(s) => format!("{dtype:?} {s:?}"),
                None => format!("{dtype:?}"),
            };
            return Err(NnError::TensorMismatch {
                tensor: name.to_string(),
                expected,
                found: format!("{:?} {:?}", view.dtype(), view.shape()),
            });
        }
        Ok(view)
    }

    /// An `f32` tensor of exactly `shape`.
    pub fn f32(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, NnError> {
        let v = self.view(name, Dtype::F32, Some(shape))?;
        Ok(v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }

    /// An `f32` tensor `[rows, cols]` with any row count.
    pub fn f32_rows(&self, name: &str, cols: usize) -> Result<Vec<f32>, NnError> {
        let rows = self.file.tensor(name).map(|v| v.shape().first().copied().unwrap_or(0)).unwrap_or(0);
        self.f32(name, &[rows, cols])
    }

    /// A `u32` tensor of `len` values.
    pub fn u32(&self, name: &str, len: usize) -> Result<Vec<u32>, NnError> {
        let v = self.view(name, Dtype::U32, Some(&[len]))?;
        Ok(v.data().chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }

    /// A `u8` tensor of `len` values.
    pub fn u8(&self, name: &str, len: usize) -> Result<Vec<u8>, NnError> {
        Ok(self.view(name, Dtype::U8, Some(&[len]))?.data().to_vec())
    }

    /// A `u8` vector of any length (its length is checked by whoever uses it).
    pub fn u8_any(&self, name: &str) -> Result<Vec<u8>, NnError> {
        Ok(self.view(name, Dtype::U8, None)?.data().to_vec())
    }

    /// Tensors named `prefix + t.name` with the shapes of `like`, in its order.
    pub fn named_like(&self, prefix: &str, like: &[NamedTensor]) -> Result<Vec<NamedTensor>, NnError> {
        like.iter()
            .map(|t| {
                Ok(NamedTensor {
                    name: t.name.clone(),
                    shape: t.shape.clone(),
                    data: self.f32(&format!("{prefix}{}", t.name), &t.shape)?,
                })
            })
            .collect()
    }
}
