//! The `HxW` panorama size syntax (`256x512`), shared by the ingest kinds' `size` parameter
//! and the pipeline's `source.size`.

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
        }
    }
}
