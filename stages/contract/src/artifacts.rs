//! What stages exchange: [`Artifacts`], named byte blobs per item and stage.
//!
//! Names that look like files (`semantic.png`, `sun.json`, `gt/semantic.png`) are outputs the
//! sink writes into the item's folder; a name `@NAME` is the value of the kind's output port
//! `NAME` ([`crate::port`]), passed downstream (`@image`, `@semantic`, `@gt.sunlight`) in a raw
//! little-endian encoding that costs a copy, not a PNG encode, to move between stages and
//! through the cache.

use pano_core::{Grid, Image};
use std::collections::BTreeMap;

/// The artifacts one stage produced for one item.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Artifacts {
    pub entries: BTreeMap<String, Vec<u8>>,
}

impl Artifacts {
    pub fn new() -> Self {
        Artifacts::default()
    }

    /// Adds an entry (builder style).
    pub fn with(mut self, name: impl Into<String>, bytes: Vec<u8>) -> Self {
        self.entries.insert(name.into(), bytes);
        self
    }

    pub fn insert(&mut self, name: impl Into<String>, bytes: Vec<u8>) {
        self.entries.insert(name.into(), bytes);
    }

    pub fn get(&self, name: &str) -> Option<&[u8]> {
        self.entries.get(name).map(Vec::as_slice)
    }

    /// Total bytes held.
    pub fn bytes(&self) -> usize {
        self.entries.values().map(Vec::len).sum()
    }

    /// Entries the sink writes (not internal).
    pub fn outputs(&self) -> impl Iterator<Item = (&String, &Vec<u8>)> {
        self.entries.iter().filter(|(k, _)| !k.starts_with('@'))
    }
}

/// Why an internal artifact could not be decoded.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("artifact `{name}`: {reason}")]
pub struct CodecError {
    pub name: String,
    pub reason: String,
}

const IMAGE_MAGIC: &[u8; 4] = b"PDI1";
const GRID8_MAGIC: &[u8; 4] = b"PDG1";
const GRIDF_MAGIC: &[u8; 4] = b"PDF1";

fn header(magic: &[u8; 4], dims: &[usize]) -> Vec<u8> {
    let mut v = magic.to_vec();
    for &d in dims {
        v.extend_from_slice(&(d as u32).to_le_bytes());
    }
    v
}

fn read_dims<const N: usize>(
    bytes: &[u8],
    magic: &[u8; 4],
    name: &str,
) -> Result<([usize; N], usize), CodecError> {
    let bad = |r: &str| CodecError {
        name: name.into(),
        reason: r.into(),
    };
    if bytes.len() < 4 + 4 * N || &bytes[..4] != magic {
        return Err(bad("wrong type or truncated header"));
    }
    let mut dims = [0usize; N];
    for (k, d) in dims.iter_mut().enumerate() {
        let o = 4 + 4 * k;
        *d = u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]) as usize;
    }
    Ok((dims, 4 + 4 * N))
}

/// Raw encoding of a float image.
pub fn encode_image(img: &Image) -> Vec<u8> {
    let mut v = header(IMAGE_MAGIC, &[img.height, img.width, img.channels]);
    v.reserve(img.data.len() * 4);
    for x in &img.data {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v
}

pub fn decode_image(bytes: &[u8], name: &str) -> Result<Image, CodecError> {
    let ([h, w, c], off) = read_dims::<3>(bytes, IMAGE_MAGIC, name)?;
    let n = h
        .checked_mul(w)
        .and_then(|x| x.checked_mul(c))
        .ok_or_else(|| CodecError {
            name: name.into(),
            reason: "size overflow".into(),
        })?;
    if bytes.len() != off + 4 * n {
        return Err(CodecError {
            name: name.into(),
            reason: format!("length {} does not match {h}x{w}x{c}", bytes.len()),
        });
    }
    let data = bytes[off..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(Image::from_vec(h, w, c, data))
}

/// Raw encoding of a byte grid (class ids, masks).
pub fn encode_grid_u8(g: &Grid<u8>) -> Vec<u8> {
    let mut v = header(GRID8_MAGIC, &[g.height, g.width]);
    v.extend_from_slice(&g.data);
    v
}

pub fn decode_grid_u8(bytes: &[u8], name: &str) -> Result<Grid<u8>, CodecError> {
    let ([h, w], off) = read_dims::<2>(bytes, GRID8_MAGIC, name)?;
    if bytes.len() != off + h * w {
        return Err(CodecError {
            name: name.into(),
            reason: format!("length {} does not match {h}x{w}", bytes.len()),
        });
    }
    Ok(Grid::from_vec(h, w, bytes[off..].to_vec()))
}

/// Raw encoding of a float grid.
pub fn encode_grid_f32(g: &Grid<f32>) -> Vec<u8> {
    let mut v = header(GRIDF_MAGIC, &[g.height, g.width]);
    for x in &g.data {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v
}

pub fn decode_grid_f32(bytes: &[u8], name: &str) -> Result<Grid<f32>, CodecError> {
    let ([h, w], off) = read_dims::<2>(bytes, GRIDF_MAGIC, name)?;
    if bytes.len() != off + 4 * h * w {
        return Err(CodecError {
            name: name.into(),
            reason: format!("length {} does not match {h}x{w}", bytes.len()),
        });
    }
    let data = bytes[off..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(Grid::from_vec(h, w, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_codecs_round_trip_and_reject_garbage() {
        let img = Image::from_vec(2, 4, 3, (0..24).map(|k| k as f32 * 0.5).collect());
        assert_eq!(decode_image(&encode_image(&img), "x").expect("img"), img);
        let g = Grid::from_vec(2, 4, vec![1u8, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(decode_grid_u8(&encode_grid_u8(&g), "g").expect("grid"), g);
        let f = Grid::from_vec(1, 2, vec![0.25f32, -1.0]);
        assert_eq!(decode_grid_f32(&encode_grid_f32(&f), "f").expect("grid"), f);
        let mut bytes = encode_image(&img);
        bytes.pop();
        assert!(decode_image(&bytes, "x").is_err());
        assert!(decode_grid_u8(b"nope", "g").is_err());
    }
}
