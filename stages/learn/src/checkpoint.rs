//! What every training loop's checkpoints share: the variables of a `VarMap` in name order
//! (a fixed order, since a `VarMap` is a hash map, so that saved optimiser state maps back
//! onto the same variables), Adam's moment estimates saved to and restored from one
//! safetensors file, and the loss CSV opened fresh or appended to on resume.

use crate::error::{LearnError, Result};
use candle_core::{Device, Tensor, Var};
use pano_nn::optim::Adam;
use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::path::Path;

/// The variables of `vm` sorted by name.
pub fn sorted_vars(vm: &candle_nn::VarMap) -> Result<Vec<Var>> {
    let data = vm
        .data()
        .lock()
        .map_err(|_| LearnError::Model("poisoned VarMap".into()))?;
    let mut named: Vec<(&String, &Var)> = data.iter().collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    Ok(named.into_iter().map(|(_, v)| v.clone()).collect())
}

/// Saves the moments of each `(prefix, optimiser)` to `path` (keys `PREFIX.m.I`,
/// `PREFIX.v.I`); returns each optimiser's step count, in order, for the caller's state
/// file.
pub fn save_adams(path: &Path, opts: &[(&str, &Adam)]) -> Result<Vec<u64>> {
    let mut tensors = HashMap::new();
    let mut steps = Vec::with_capacity(opts.len());
    for (prefix, o) in opts {
        let (st, moments) = o.state();
        steps.push(st);
        for (i, (m, v)) in moments.into_iter().enumerate() {
            tensors.insert(
                format!("{prefix}.m.{i}"),
                Tensor::from_slice(m, m.len(), &Device::Cpu)?,
            );
            tensors.insert(
                format!("{prefix}.v.{i}"),
                Tensor::from_slice(v, v.len(), &Device::Cpu)?,
            );
        }
    }
    candle_core::safetensors::save(&tensors, path).map_err(|e| LearnError::BadFile {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    Ok(steps)
}

/// Restores what [`save_adams`] wrote into optimisers over the same variables; `steps[k]`
/// is the step count of `opts[k]` (0 when missing).
pub fn load_adams(path: &Path, opts: &mut [(&str, &mut Adam)], steps: &[u64]) -> Result<()> {
    let t =
        candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| LearnError::BadFile {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    for (k, (prefix, o)) in opts.iter_mut().enumerate() {
        let n = o.state().1.len();
        let mut moments = Vec::with_capacity(n);
        for i in 0..n {
            let get = |what: &str| -> Result<Vec<f32>> {
                let key = format!("{prefix}.{what}.{i}");
                let v = t.get(&key).ok_or_else(|| LearnError::BadFile {
                    path: path.to_path_buf(),
                    reason: format!("no {key}"),
                })?;
                Ok(v.to_vec1::<f32>()?)
            };
            moments.push((get("m")?, get("v")?));
        }
        o.set_state(steps.get(k).copied().unwrap_or(0), moments)?;
    }
    Ok(())
}

/// The loss CSV of a run: appended to when `resumed`, else truncated and given `header`
/// (a resumed run without a CSV, or with an empty one, gets the header too).
///
/// A resumed run appends to the CSV only when its header is `header`: a log written with
/// other columns (an older version's loss terms) would be misread by every column after the
/// first difference, so it is refused with the reason.
pub fn open_loss_log(csv: &Path, header: &str, resumed: bool) -> Result<std::fs::File> {
    let mut first_line = String::new();
    if resumed && csv.is_file() {
        let f = std::fs::File::open(csv).map_err(|e| LearnError::io(csv, e))?;
        std::io::BufReader::new(f)
            .read_line(&mut first_line)
            .map_err(|e| LearnError::io(csv, e))?;
        let first = first_line.trim_end();
        if !first.is_empty() && first != header {
            return Err(LearnError::BadFile {
                path: csv.into(),
                reason: format!(
                    "its columns `{first}` are not this version's `{header}`; resume \
                     from a copy of the checkpoint in a new --out, or move the CSV away"
                ),
            });
        }
    }
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(resumed)
        .write(true)
        .truncate(!resumed)
        .open(csv)
        .map_err(|e| LearnError::io(csv, e))?;
    if !resumed || first_line.trim_end().is_empty() {
        writeln!(log, "{header}").map_err(|e| LearnError::io(csv, e))?;
    }
    Ok(log)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resumed_loss_log_must_have_the_same_columns() {
        let dir = tempfile::tempdir().expect("tmp");
        let csv = dir.path().join("run.loss.csv");
        // Resumed without a CSV (a checkpoint copied into a new folder): the header first.
        drop(open_loss_log(&csv, "step,loss", true).expect("resume without a log"));
        assert_eq!(std::fs::read_to_string(&csv).expect("read"), "step,loss\n");
        drop(open_loss_log(&csv, "step,loss", false).expect("fresh"));
        // The same header: appended to.
        let mut log = open_loss_log(&csv, "step,loss", true).expect("resume");
        writeln!(log, "1,0.5").expect("write");
        drop(log);
        assert_eq!(
            std::fs::read_to_string(&csv).expect("read"),
            "step,loss\n1,0.5\n"
        );
        // Another header: refused, and the log is left as it was.
        let e = open_loss_log(&csv, "step,loss,extra", true).expect_err("other columns");
        assert!(e.to_string().contains("step,loss,extra"), "{e}");
        assert_eq!(
            std::fs::read_to_string(&csv).expect("read"),
            "step,loss\n1,0.5\n"
        );
    }
}
