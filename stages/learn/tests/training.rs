//! Training behaviour on small synthetic rooms rendered here: the teacher's loss falls,
//! a run resumes from its checkpoint, the loss curve files are written, and the student's
//! transfer loss sends gradients through the perspective warp into the network.

use pano_learn::net::{Net, NetSpec};
use pano_learn::train_semantic::{
    class_weights, student_loss, teacher_loss, StudentParams, TeacherParams,
};
use pano_learn::trainer::{step_rng, train, TrainRun};

mod common;

#[test]
fn teacher_loss_falls_and_training_resumes() {
    let sc = common::scenes(100, 3, 64);
    let tp = TeacherParams {
        batch: 4,
        crop: 32,
        class_weights: class_weights(&sc),
        retexture: None,
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let mut run = TrainRun {
        out_dir: dir.path().to_path_buf(),
        name: "t".into(),
        steps: 100,
        lr: 3e-3,
        lr_final_frac: 0.2,
        seed: 7,
        checkpoint_every: 20,
        resume: false,
    };
    let mut net = Net::new(NetSpec::segmentation(vec![8, 16], 16), 3).expect("net");
    let mut losses = Vec::new();
    let s = train(
        &run,
        &mut net,
        |n, _, rng| teacher_loss(n, &sc, &tp, rng),
        |p| losses.push(p.loss),
    )
    .expect("train");
    let first: f64 = losses[..10].iter().sum::<f64>() / 10.0;
    let last: f64 = losses[losses.len() - 10..].iter().sum::<f64>() / 10.0;
    assert!(last < 0.8 * first, "loss {first:.3} -> {last:.3}");
    assert!(run.csv_path().is_file() && run.plot_path().is_file() && s.weights.is_file());
    // Resuming continues from the last checkpoint (step 100) to 110.
    run.steps = 110;
    run.resume = true;
    let mut net2 = Net::new(NetSpec::segmentation(vec![8, 16], 16), 99).expect("net");
    let s2 = train(
        &run,
        &mut net2,
        |n, _, rng| teacher_loss(n, &sc, &tp, rng),
        |_| {},
    )
    .expect("resume");
    assert_eq!(s2.resumed_from, Some(100));
    let rows = std::fs::read_to_string(run.csv_path())
        .expect("csv")
        .lines()
        .count();
    assert_eq!(rows, 1 + 110, "header + one row per step");
    // The saved weights reload to the same network output.
    let back = Net::load(&s2.weights).expect("load");
    let x = candle_core::Tensor::rand(0f32, 1f32, (1, 32, 64, 4), &candle_core::Device::Cpu)
        .expect("x");
    let output = |n: &Net| -> Vec<f32> {
        n.infer(&x)
            .and_then(|y| Ok(y.flatten_all()?.to_vec1::<f32>()?))
            .expect("inference")
    };
    let (a, b) = (output(&net2), output(&back));
    assert_eq!(a, b);
}

#[test]
fn student_transfer_loss_reaches_the_network_through_the_warp() {
    let sc = common::scenes(100, 2, 32);
    let teacher = Net::new(NetSpec::segmentation(vec![8, 16], 16), 1).expect("teacher");
    let student = Net::new(NetSpec::segmentation(vec![8, 16], 16), 2).expect("student");
    let only_trans = StudentParams {
        batch: 1,
        views: 2,
        crop: 16,
        w_trans: 1.0,
        w_reg: 0.0,
        w_sup: 0.0,
        class_weights: [1.0; pano_core::semantic::NUM_CLASSES],
        retexture: None,
    };
    let loss =
        student_loss(&student, &teacher, &sc, &only_trans, &mut step_rng(1, 0)).expect("loss");
    let grads = loss.backward().expect("backward");
    let vars = student.vm.all_vars();
    let nonzero = vars
        .iter()
        .filter_map(|v| grads.get(v.as_tensor()))
        .filter(|g| {
            g.abs()
                .and_then(|a| a.sum_all())
                .and_then(|s| s.to_scalar::<f32>())
                .unwrap_or(0.0)
                > 0.0
        })
        .count();
    assert!(
        nonzero >= vars.len() / 2,
        "{nonzero} of {} parameters got a gradient",
        vars.len()
    );
}

/// A run interrupted after a checkpoint and resumed ends with the same weights as an
/// uninterrupted one: the checkpoint carries Adam's moments and step count, not only the
/// weights (with fresh moments the resumed steps would differ).
#[test]
fn interrupted_and_resumed_run_equals_the_uninterrupted_one() {
    let sc = common::scenes(100, 2, 64);
    let tp = TeacherParams {
        batch: 2,
        crop: 32,
        class_weights: class_weights(&sc),
        retexture: None,
    };
    let spec = NetSpec::segmentation(vec![8, 16], 16);
    let run_in = |dir: &std::path::Path| TrainRun {
        out_dir: dir.to_path_buf(),
        name: "t".into(),
        steps: 24,
        lr: 3e-3,
        lr_final_frac: 0.2,
        seed: 7,
        checkpoint_every: 12,
        resume: false,
    };
    let weights = |n: &Net| -> Vec<f32> {
        let mut names: Vec<String> = n.vm.data().lock().expect("vars").keys().cloned().collect();
        names.sort();
        let data = n.vm.data().lock().expect("vars");
        names
            .iter()
            .flat_map(|k| {
                data[k]
                    .flatten_all()
                    .and_then(|t| t.to_vec1::<f32>())
                    .expect("weights")
            })
            .collect()
    };
    let whole_dir = tempfile::tempdir().expect("tempdir");
    let mut whole = Net::new(spec.clone(), 3).expect("net");
    train(
        &run_in(whole_dir.path()),
        &mut whole,
        |n, _, rng| teacher_loss(n, &sc, &tp, rng),
        |_| {},
    )
    .expect("uninterrupted run");

    let dir = tempfile::tempdir().expect("tempdir");
    let mut run = run_in(dir.path());
    let mut first = Net::new(spec.clone(), 3).expect("net");
    let crash = train(
        &run,
        &mut first,
        |n, step, rng| {
            if step == 12 {
                return Err(pano_learn::error::LearnError::Model(
                    "simulated crash".into(),
                ));
            }
            teacher_loss(n, &sc, &tp, rng)
        },
        |_| {},
    );
    assert!(crash.is_err(), "the first run stops at step 12");
    run.resume = true;
    let mut resumed = Net::new(spec, 99).expect("net");
    let s = train(
        &run,
        &mut resumed,
        |n, _, rng| teacher_loss(n, &sc, &tp, rng),
        |_| {},
    )
    .expect("resumed run");
    assert_eq!(s.resumed_from, Some(12));
    let (a, b) = (weights(&whole), weights(&resumed));
    assert_eq!(a.len(), b.len());
    let max_diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(max_diff < 1e-5, "resumed weights differ by {max_diff}");
}
