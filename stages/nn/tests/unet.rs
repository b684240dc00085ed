//! The U-Net: the issue's architecture (parameters, FLOPs), panorama equivariance,
//! safetensors round trip, inference without a graph, gradients reaching every
//! parameter, Adam against candle-nn's, and learning on a real panorama.

mod common;

use candle_core::{DType, Device, Tensor};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use pano_nn::layers::{Norm, UNet, UNetConfig, Upsample};
use pano_nn::ops::Activation;
use pano_nn::optim::Adam;

fn small(in_c: usize, out_c: usize) -> UNetConfig {
    UNetConfig {
        channels: vec![4, 8],
        bottleneck: 8,
        ..UNetConfig::reference(in_c, out_c)
    }
}

fn build(cfg: &UNetConfig) -> (VarMap, UNet) {
    let vm = VarMap::new();
    let net = UNet::new(
        VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
        cfg.clone(),
    )
    .unwrap();
    (vm, net)
}

#[test]
fn reference_architecture_has_the_issues_size() {
    let cfg = UNetConfig::reference(3, 3);
    let (vm, _net) = build(&cfg);
    let counted: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
    assert_eq!(counted, cfg.num_params());
    assert_eq!(counted, 5_680_931);
    let gflop = cfg.forward_flops(256, 512) as f64 / 1e9;
    assert!((gflop - 60.7).abs() < 0.1, "{gflop} GFLOP");
}

#[test]
fn rolling_the_panorama_rolls_the_output() {
    // Circular column padding, pooling and upsampling aligned to 4 = 2^levels: shifting
    // the input by 4 columns shifts the output by exactly 4 columns.
    let (_vm, net) = build(&small(3, 2));
    let x = common::rand_t(&[1, 8, 16, 3], 5);
    let rolled = Tensor::cat(
        &[&x.narrow(2, 12, 4).unwrap(), &x.narrow(2, 0, 12).unwrap()],
        2,
    )
    .unwrap();
    let y = net.infer(&x).unwrap();
    let y_rolled = net.infer(&rolled).unwrap();
    let want = Tensor::cat(
        &[&y.narrow(2, 12, 4).unwrap(), &y.narrow(2, 0, 12).unwrap()],
        2,
    )
    .unwrap();
    assert!(common::rel_err(&y_rolled, &want) < 1e-5);
    assert_eq!(y.dims(), &[1, 8, 16, 2]);
}

#[test]
fn weights_round_trip_through_safetensors() {
    let cfg = small(3, 3);
    let (vm, net) = build(&cfg);
    let dir = std::env::temp_dir().join(format!("pano-nn-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("unet.safetensors");
    vm.save(&path).unwrap();
    let (mut vm2, net2) = build(&cfg);
    vm2.load(&path).unwrap();
    let x = common::rand_t(&[2, 8, 16, 3], 9);
    let (a, b) = (net.infer(&x).unwrap(), net2.infer(&x).unwrap());
    assert_eq!(common::values(&a), common::values(&b));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn inference_matches_training_forward_without_a_graph() {
    // With group norm, inference normalises each conv output in place.
    for norm in [Norm::None, Norm::Group(2)] {
        let (_vm, net) = build(&UNetConfig {
            norm,
            ..small(3, 3)
        });
        let x = common::rand_t(&[1, 8, 16, 3], 2);
        let a = net.forward(&x).unwrap();
        let b = net.infer(&x).unwrap();
        assert!(a.track_op());
        assert!(!b.track_op());
        assert_eq!(common::values(&a), common::values(&b), "{norm:?}");
        // Frozen parameters, input gradient (a perceptual loss): nothing in place there.
        let xv = common::var(&[1, 8, 16, 3], 3);
        let feats = net.encoder_features(xv.as_tensor(), false).unwrap();
        let loss = feats[1].sqr().unwrap().sum_all().unwrap();
        let g = loss.backward().unwrap();
        let gx = g.get(xv.as_tensor()).expect("gradient to the input");
        let gn: f32 = gx.sqr().unwrap().sum_all().unwrap().to_scalar().unwrap();
        assert!(gn.is_finite() && gn > 0.0, "{norm:?}");
    }
}

#[test]
fn every_variant_backpropagates_to_every_parameter() {
    for (norm, up, out_act) in [
        (Norm::None, Upsample::Nearest, Activation::Identity),
        (Norm::Group(2), Upsample::Bilinear, Activation::Sigmoid),
        (Norm::Instance, Upsample::Nearest, Activation::Tanh),
    ] {
        let cfg = UNetConfig {
            norm,
            upsample: up,
            out_act,
            ..small(2, 3)
        };
        let (vm, net) = build(&cfg);
        let x = common::rand_t(&[2, 8, 8, 2], 4);
        let loss = net.forward(&x).unwrap().sqr().unwrap().mean_all().unwrap();
        let grads = loss.backward().unwrap();
        let vars = vm.all_vars();
        assert_eq!(
            vars.iter().map(|v| v.elem_count()).sum::<usize>(),
            cfg.num_params()
        );
        for v in &vars {
            let g = grads
                .get(v.as_tensor())
                .expect("gradient for every parameter");
            let norm: f32 = g.sqr().unwrap().sum_all().unwrap().to_scalar().unwrap();
            assert!(norm.is_finite() && norm > 0.0, "{cfg:?}: zero gradient");
        }
    }
}

#[test]
fn seeded_initialisation_is_reproducible() {
    let cfg = small(3, 2);
    let (vm_a, net_a) = build(&cfg);
    let (vm_b, net_b) = build(&cfg);
    pano_nn::layers::init::reseed(&vm_a, 11).unwrap();
    pano_nn::layers::init::reseed(&vm_b, 11).unwrap();
    let x = common::rand_t(&[1, 8, 16, 3], 3);
    let (a, b) = (net_a.infer(&x).unwrap(), net_b.infer(&x).unwrap());
    assert_eq!(common::values(&a), common::values(&b));
    pano_nn::layers::init::reseed(&vm_b, 12).unwrap();
    assert_ne!(
        common::values(&a),
        common::values(&net_b.infer(&x).unwrap())
    );
}

#[test]
fn bad_input_sizes_are_rejected() {
    let (_vm, net) = build(&small(3, 3));
    assert!(net.infer(&common::rand_t(&[1, 6, 16, 3], 1)).is_err());
    assert!(net.infer(&common::rand_t(&[1, 8, 16, 2], 1)).is_err());
    let bad = UNetConfig {
        channels: vec![],
        ..small(3, 3)
    };
    let vm = VarMap::new();
    assert!(UNet::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), bad).is_err());
}

#[test]
fn adam_matches_candle_nn_adamw_without_decay() {
    let a = common::var(&[300], 1);
    let b = candle_core::Var::from_tensor(&a.as_tensor().copy().unwrap()).unwrap();
    let target = common::rand_t(&[300], 2);
    let mut ours = Adam::new(vec![a.clone()], 0.01).unwrap();
    let params = candle_nn::ParamsAdamW {
        lr: 0.01,
        weight_decay: 0.0,
        ..Default::default()
    };
    let mut theirs = candle_nn::AdamW::new(vec![b.clone()], params).unwrap();
    for _ in 0..5 {
        let la = (a.as_tensor() - &target)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap();
        ours.step(&la.backward().unwrap()).unwrap();
        let lb = (b.as_tensor() - &target)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap();
        theirs.step(&lb.backward().unwrap()).unwrap();
    }
    assert!(common::rel_err(a.as_tensor(), b.as_tensor()) < 1e-5);
}

/// A real panorama from shared/data, tone-mapped and reduced to `h x 2h`, as NHWC.
fn real_panorama(h: usize) -> Option<Tensor> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    let path = dir.join("st_fagans_interior_1k.hdr");
    if !path.exists() {
        eprintln!(
            "skipping: {} not found (shared data absent)",
            path.display()
        );
        return None;
    }
    let img = pano_core::io::read_image(&path, &Default::default())
        .unwrap()
        .image;
    let small = pano_core::resize::resize_area(&img, h, 2 * h);
    let exp = pano_core::color::auto_exposure(&small, 0.5, 0.18);
    let ldr = pano_core::color::tonemap_srgb(&small, exp);
    Some(Tensor::from_vec(ldr.data, (1, h, 2 * h, 3), &Device::Cpu).unwrap())
}

#[test]
fn learns_the_luminance_of_a_real_panorama() {
    let Some(x) = real_panorama(32) else { return };
    let w = Tensor::new(&[0.2126f32, 0.7152, 0.0722], &Device::Cpu).unwrap();
    let target = x.broadcast_mul(&w).unwrap().sum_keepdim(3).unwrap();
    let cfg = UNetConfig {
        channels: vec![8, 16],
        bottleneck: 16,
        ..UNetConfig::reference(3, 1)
    };
    let (vm, net) = build(&cfg);
    pano_nn::layers::init::reseed(&vm, 7).unwrap();
    let mut opt = Adam::new(vm.all_vars(), 3e-3).unwrap();
    let mut losses = Vec::new();
    for _ in 0..120 {
        let loss = pano_nn::loss::l1(&net.forward(&x).unwrap(), &target).unwrap();
        losses.push(loss.to_scalar::<f32>().unwrap());
        opt.step(&loss.backward().unwrap()).unwrap();
    }
    let (first, last) = (losses[0], *losses.last().unwrap());
    assert!(last < 0.25 * first, "L1 {first} -> {last}");
    assert!(last < 0.045, "L1 after training {last}");
}
