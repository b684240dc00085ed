//! The `HxW` panorama size syntax (`256x512`), shared by the ingest kinds' `size` parameter
//! and the pipeline's `source.size`: [`parse_size`], and [`PanoSize`], the typed parameter
//! that parses it once, when the parameters are.

use std::fmt;

/// A panorama size `HxW` (W = 2H), written and read as the string `"256x512"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PanoSize {
    pub height: usize,
    pub width: usize,
}

impl Default for PanoSize {
    fn default() -> Self {
        PanoSize {
            height: 256,
            width: 512,
        }
    }
}

impl fmt::Display for PanoSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.height, self.width)
    }
}

impl serde::Serialize for PanoSize {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for PanoSize {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        let (height, width) = parse_size(&s).map_err(serde::de::Error::custom)?;
        Ok(PanoSize { height, width })
    }
}

/// Parses `HxW` with a 2:1 aspect and H in 16..=8192.
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = s
        .split_once('x')
        .ok_or_else(|| format!("`{s}` is not HxW (e.g. 256x512)"))?;
    let h: usize = h
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: height is not a number"))?;
    let w: usize = w
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: width is not a number"))?;
    if h < 16 || w != 2 * h {
        return Err(format!(
            "`{s}`: a panorama size must be HxW with W = 2H (2:1) and H at least 16"
        ));
    }
    if h > 8192 {
        return Err(format!("`{s}`: height above 8192"));
    }
    Ok((h, w))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_must_be_two_to_one() {
        assert_eq!(parse_size("256x512"), Ok((256, 512)));
        for bad in ["256", "256x256", "8x16", "axb", "16384x32768"] {
            assert!(parse_size(bad).is_err(), "{bad}");
            assert!(serde_json::from_str::<PanoSize>(&format!("\"{bad}\"")).is_err());
        }
        let s: PanoSize = serde_json::from_str("\"128x256\"").expect("size");
        assert_eq!((s.height, s.width), (128, 256));
        assert_eq!(serde_json::to_string(&s).expect("json"), "\"128x256\"");
    }
}
