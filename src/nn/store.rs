//! Network weights on disk: a named collection of tensors ([`TensorSet`]) in the safetensors
//! format, with string metadata.
//!
//! Several networks (and their Adam states) write prefixed tensors into one [`TensorSet`], the
//! caller adds its own metadata entries, and [`TensorSet::save`] writes the file atomically
//! (through `fsio`: a temporary, fsync, rename). Tensors are stored little-endian in the network's float type
//! (f32 for training in [`crate::nn::Real`]), weights with shape `[out, in]` as PyTorch does;
//! loading converts f32 <-> f64 when the file's type differs. Metadata always holds `format`
//! (`wac-nn`), `format_version` (`1`) and `crc32`, the CRC-32 (zlib's) of every tensor's bytes
//! concatenated in name order, so a bit flip in the data is caught on load. Each network adds
//! `{prefix}.arch`, a JSON description of its architecture.
//!
//! From Python: `from safetensors.numpy import load_file; w = load_file("actor.safetensors")`,
//! and `safe_open(path, "np").metadata()` for the metadata (`json.loads` the `*.arch` entries).
//! A file edited in Python must drop the `crc32` entry (it is checked only when present).
//!
//! Every failure (missing, truncated, corrupt or mismatched file) is a one-line
//! [`Error::Model`] or [`Error::Io`], never a panic.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, View};

use crate::error::{Error, Result};
use crate::nn::float::Float;

/// The value of the `format` metadata entry.
pub const FORMAT: &str = "wac-nn";
/// The version of the layout written by this code (`format_version`).
pub const FORMAT_VERSION: u32 = 1;

/// One named tensor inside a flat parameter vector: its name (without prefix), its shape
/// (row-major, PyTorch's convention) and where it starts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSlot {
    /// Name relative to the network's prefix, e.g. `layers.0.weight`.
    pub name: String,
    /// Shape, e.g. `[64, 16]` for a weight `[out, in]`.
    pub shape: Vec<usize>,
    /// Offset of the first element in the flat vector.
    pub offset: usize,
}

impl TensorSlot {
    /// A slot.
    pub fn new(name: String, shape: Vec<usize>, offset: usize) -> Self {
        TensorSlot {
            name,
            shape,
            offset,
        }
    }
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    /// True if the tensor has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A float tensor held as little-endian bytes.
#[derive(Clone, Debug, PartialEq)]
struct Stored {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &Stored {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

fn dtype_of<T: Float>() -> Dtype {
    if T::BYTES == 4 {
        Dtype::F32
    } else {
        Dtype::F64
    }
}

/// A named collection of tensors plus string metadata: what one safetensors file holds.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorSet {
    tensors: BTreeMap<String, Stored>,
    metadata: BTreeMap<String, String>,
    origin: String,
}

impl Default for TensorSet {
    fn default() -> Self {
        Self::new()
    }
}

impl TensorSet {
    /// An empty set (its metadata holds the format name and version).
    pub fn new() -> Self {
        let mut metadata = BTreeMap::new();
        metadata.insert("format".to_string(), FORMAT.to_string());
        metadata.insert("format_version".to_string(), FORMAT_VERSION.to_string());
        TensorSet {
            tensors: BTreeMap::new(),
            metadata,
            origin: "tensor set".to_string(),
        }
    }

    /// Where the set came from (a path once loaded), for error messages.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// Add tensor `name` with `shape` and row-major `values`. Fails on a duplicate name or a
    /// shape that does not match the number of values.
    pub fn insert<T: Float>(&mut self, name: &str, shape: &[usize], values: &[T]) -> Result<()> {
        if self.tensors.contains_key(name) {
            return Err(Error::Model(format!("tensor `{name}` written twice")));
        }
        if shape.iter().product::<usize>() != values.len() {
            return Err(Error::Model(format!(
                "tensor `{name}`: shape {shape:?} does not hold {} values",
                values.len()
            )));
        }
        let mut bytes = Vec::with_capacity(values.len() * T::BYTES);
        T::encode_le(values, &mut bytes);
        self.tensors.insert(
            name.to_string(),
            Stored {
                dtype: dtype_of::<T>(),
                shape: shape.to_vec(),
                bytes,
            },
        );
        Ok(())
    }

    /// Add every slot of a flat vector as `{prefix}.{slot.name}`.
    pub fn insert_flat<T: Float>(
        &mut self,
        prefix: &str,
        slots: &[TensorSlot],
        data: &[T],
    ) -> Result<()> {
        for s in slots {
            let end = s.offset + s.len();
            let values = data.get(s.offset..end).ok_or_else(|| {
                Error::Model(format!(
                    "tensor `{prefix}.{}` lies outside its vector",
                    s.name
                ))
            })?;
            self.insert(&format!("{prefix}.{}", s.name), &s.shape, values)?;
        }
        Ok(())
    }

    /// Tensor `name` as values of type `T`, checking that it exists, has `shape`, is f32 or
    /// f64 (converted to `T`) and holds only finite values.
    pub fn get<T: Float>(&self, name: &str, shape: &[usize]) -> Result<Vec<T>> {
        let t = self
            .tensors
            .get(name)
            .ok_or_else(|| Error::Model(format!("{}: no tensor `{name}`", self.origin)))?;
        if t.shape != shape {
            return Err(Error::Model(format!(
                "{}: tensor `{name}` has shape {:?}, expected {shape:?}",
                self.origin, t.shape
            )));
        }
        let values: Vec<T> = match t.dtype {
            Dtype::F32 => <f32 as Float>::decode_le(&t.bytes)
                .into_iter()
                .map(|x| T::of_f64(f64::from(x)))
                .collect(),
            Dtype::F64 => <f64 as Float>::decode_le(&t.bytes)
                .into_iter()
                .map(T::of_f64)
                .collect(),
            other => {
                return Err(Error::Model(format!(
                    "{}: tensor `{name}` has dtype {other:?}, expected F32 or F64",
                    self.origin
                )));
            }
        };
        if let Some(i) = values.iter().position(|v| !v.as_f64().is_finite()) {
            return Err(Error::Model(format!(
                "{}: tensor `{name}` has a non-finite value at {i}",
                self.origin
            )));
        }
        Ok(values)
    }

    /// Read every slot `{prefix}.{slot.name}` into the flat vector `data` (all or nothing).
    pub fn read_flat<T: Float>(
        &self,
        prefix: &str,
        slots: &[TensorSlot],
        data: &mut [T],
    ) -> Result<()> {
        let mut staged = Vec::with_capacity(slots.len());
        for s in slots {
            let name = format!("{prefix}.{}", s.name);
            let v = self.get::<T>(&name, &s.shape)?;
            if s.offset + v.len() > data.len() {
                return Err(Error::Model(format!(
                    "tensor `{name}` lies outside its vector"
                )));
            }
            staged.push((s.offset, v));
        }
        for (off, v) in staged {
            data[off..off + v.len()].copy_from_slice(&v);
        }
        Ok(())
    }

    /// True if tensor `name` is present.
    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// The tensor names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// The shape of tensor `name`, if present.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|t| t.shape.as_slice())
    }

    /// Set metadata `key` (replacing any earlier value).
    pub fn set_meta(&mut self, key: &str, value: impl Into<String>) {
        self.metadata.insert(key.to_string(), value.into());
    }

    /// Metadata `key`, if present.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// Metadata `key`, or an error naming the file and the key.
    pub fn require_meta(&self, key: &str) -> Result<&str> {
        self.meta(key)
            .ok_or_else(|| Error::Model(format!("{}: metadata has no `{key}`", self.origin)))
    }

    /// All metadata entries.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// CRC-32 of every tensor's bytes in name order.
    fn checksum(&self) -> u32 {
        let mut crc = Crc32::new();
        for t in self.tensors.values() {
            crc.update(&t.bytes);
        }
        crc.finish()
    }

    /// The file's bytes (safetensors layout, metadata including the checksum).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        meta.insert("crc32".to_string(), format!("{:08x}", self.checksum()));
        safetensors::serialize(
            self.tensors.iter().map(|(k, v)| (k.as_str(), v)),
            Some(meta),
        )
        .map_err(|e| Error::Model(format!("cannot encode tensors: {e}")))
    }

    /// Parse a file's bytes; `origin` names it in error messages. Checks the safetensors
    /// layout, the format name and version, and the checksum when present.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<TensorSet> {
        let bad = |m: String| Error::Model(format!("{origin}: {m}"));
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| bad(format!("not a valid safetensors file ({e})")))?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| bad(format!("not a valid safetensors file ({e})")))?;
        let mut metadata: BTreeMap<String, String> = header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        match metadata.get("format").map(String::as_str) {
            Some(FORMAT) => {}
            Some(other) => return Err(bad(format!("format is `{other}`, expected `{FORMAT}`"))),
            None => {
                return Err(bad(format!(
                    "metadata has no `format` (expected `{FORMAT}`)"
                )));
            }
        }
        let version = metadata
            .get("format_version")
            .map(String::as_str)
            .unwrap_or("");
        match version.parse::<u32>() {
            Ok(v) if (1..=FORMAT_VERSION).contains(&v) => {}
            _ => {
                return Err(bad(format!(
                    "format_version `{version}` is not supported (this build reads 1 to {FORMAT_VERSION})"
                )));
            }
        }
        let crc = metadata.remove("crc32");
        let mut tensors = BTreeMap::new();
        for (name, view) in st.iter() {
            tensors.insert(
                name.to_string(),
                Stored {
                    dtype: view.dtype(),
                    shape: view.shape().to_vec(),
                    bytes: view.data().to_vec(),
                },
            );
        }
        let set = TensorSet {
            tensors,
            metadata,
            origin: origin.to_string(),
        };
        if let Some(crc) = crc {
            let got = format!("{:08x}", set.checksum());
            if got != crc {
                return Err(bad(format!(
                    "checksum mismatch (stored {crc}, data {got}): the file is corrupt"
                )));
            }
        }
        Ok(set)
    }

    /// Write the set to `path` through [`crate::fsio::write_atomic`] (a temporary beside it,
    /// fsync, rename; in place if `path` is a device or FIFO).
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        crate::fsio::write_atomic(path, &bytes)
    }

    /// Read and check the file at `path` (see [`TensorSet::from_bytes`]).
    pub fn load(path: &Path) -> Result<TensorSet> {
        let bytes = fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }
}

/// CRC-32 (IEEE 802.3, reflected, as zlib's `crc32`), bytewise with a table built at compile time.
struct Crc32(u32);

const CRC_TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

impl Crc32 {
    fn new() -> Self {
        Crc32(0xFFFF_FFFF)
    }
    fn update(&mut self, bytes: &[u8]) {
        let mut c = self.0;
        for &b in bytes {
            c = CRC_TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
        }
        self.0 = c;
    }
    fn finish(&self) -> u32 {
        self.0 ^ 0xFFFF_FFFF
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_zlib() {
        let mut c = Crc32::new();
        c.update(b"123456789");
        assert_eq!(c.finish(), 0xCBF4_3926);
    }

    #[test]
    fn set_round_trips_through_bytes() {
        let mut s = TensorSet::new();
        s.insert("a.w", &[2, 3], &[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0])
            .expect("insert");
        s.insert("b", &[1], &[0.25f64]).expect("insert");
        s.set_meta("note", "hello");
        assert!(s.insert("b", &[1], &[0.5f64]).is_err());
        assert!(s.insert("c", &[2], &[0.5f64]).is_err());
        let bytes = s.to_bytes().expect("encode");
        let t = TensorSet::from_bytes(&bytes, "mem").expect("decode");
        assert_eq!(t.meta("note"), Some("hello"));
        assert_eq!(
            t.get::<f32>("a.w", &[2, 3]).expect("a.w"),
            vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
        assert_eq!(t.get::<f64>("a.w", &[2, 3]).expect("a.w as f64")[5], 6.0);
        assert_eq!(t.get::<f32>("b", &[1]).expect("b"), vec![0.25]);
        assert!(t.get::<f32>("a.w", &[3, 2]).is_err());
        assert!(t.get::<f32>("nope", &[1]).is_err());
    }

    #[test]
    fn non_finite_values_are_refused_on_read() {
        let mut s = TensorSet::new();
        s.insert("x", &[2], &[1.0f32, f32::NAN]).expect("insert");
        let t = TensorSet::from_bytes(&s.to_bytes().expect("encode"), "mem").expect("decode");
        let e = t.get::<f32>("x", &[2]).expect_err("NaN refused");
        assert!(e.to_string().contains("non-finite"), "{e}");
    }
}
