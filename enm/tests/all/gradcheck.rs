//! Analytic gradients (f64 path) against central finite differences, for the
//! grid features and every layer's weights and biases, with the Eikonal path.

use crate::common;

use enm::gradient::{loss, loss_and_gradient};
use enm::loss::{Batch, LossParams};
use enm::net::{Network, positional_encoding};
use enm::paper_gradient::loss_and_gradient_paper;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

fn batch(net: &Network<f64>, seed: u64) -> Batch<f64> {
    batch_of(net, seed, 3, (10, 5))
}

/// `n_rays` random rays with `spr` surface and `fpr` free samples each.
fn batch_of(
    net: &Network<f64>,
    seed: u64,
    n_rays: usize,
    (spr, fpr): (usize, usize),
) -> Batch<f64> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut u = move || (rng.next_u32() >> 8) as f64 / 16_777_216.0;
    let pel = net.shape.pe_len();
    let mut b = Batch {
        n_rays,
        surf_per_ray: spr,
        free_per_ray: fpr,
        surf_x: vec![],
        surf_y: vec![],
        surf_t: vec![],
        ray_pe: vec![],
        free_x: vec![],
        free_y: vec![],
    };
    for _ in 0..n_rays {
        let a = u() * std::f64::consts::TAU;
        let mut pe = vec![0.0; pel];
        positional_encoding(a, net.shape.pe_bands, &mut pe);
        b.ray_pe.extend(pe);
        for _ in 0..spr {
            b.surf_x.push(-0.85 + u() * 0.8);
            b.surf_y.push(-0.35 + u() * 0.6);
            b.surf_t.push(u() * 0.35 - 0.1);
        }
        for _ in 0..fpr {
            b.free_x.push(-0.85 + u() * 0.8);
            b.free_y.push(-0.35 + u() * 0.6);
        }
    }
    b
}

fn check(lp: LossParams, seed: u64) {
    let net: Network<f64> = common::random_network(seed, 12, 10, 0.0).cast();
    let b = batch(&net, seed + 100);
    let g = loss_and_gradient::<f64>(&net, &b, &lp);
    let h = 1e-6;
    let fd = |f: &dyn Fn(&mut Network<f64>, f64)| {
        let mut p = net.clone();
        f(&mut p, h);
        let mut m = net.clone();
        f(&mut m, -h);
        (loss::<f64>(&p, &b, &lp).total - loss::<f64>(&m, &b, &lp).total) / (2.0 * h)
    };
    let close = |a: f64, n: f64, what: &str| {
        let err = (a - n).abs();
        assert!(
            err <= 1e-3 * a.abs().max(n.abs()) + 1e-8,
            "{what}: analytic {a:e} vs finite difference {n:e}"
        );
    };
    // Grid features: every corner touched by a sample (nonzero gradient) and
    // some that are not (gradient must be zero).
    let mut nonzero = 0;
    for i in 0..net.features.len() {
        let n = fd(&|p, e| p.features[i] += e);
        close(g.grid[i], n, &format!("grid feature {i}"));
        if g.grid[i] != 0.0 {
            nonzero += 1;
        }
    }
    assert!(nonzero > 40, "only {nonzero} grid gradients are nonzero");
    // Every layer's weights and biases.
    let n_layers = net.layers().len();
    let mut k = 0;
    for li in 0..n_layers {
        let (nw, nb) = {
            let l = &net.layers()[li];
            (l.w.len(), l.b.len())
        };
        let mut layer_nonzero = 0;
        for wi in 0..nw {
            let n = fd(&|p, e| p.layers_mut()[li].w[wi] += e);
            close(g.mlp[k], n, &format!("layer {li} weight {wi}"));
            layer_nonzero += (g.mlp[k] != 0.0) as usize;
            k += 1;
        }
        for bi in 0..nb {
            let n = fd(&|p, e| p.layers_mut()[li].b[bi] += e);
            close(g.mlp[k], n, &format!("layer {li} bias {bi}"));
            layer_nonzero += (g.mlp[k] != 0.0) as usize;
            k += 1;
        }
        assert!(layer_nonzero > 0, "layer {li} has an all-zero gradient");
    }
    assert_eq!(k, g.mlp.len());
}

#[test]
fn gradients_match_finite_differences() {
    let lp = LossParams {
        bce_scale: 20.0,
        eikonal_weight: 0.1,
        eikonal_eps: 0.02,
        eikonal_stride: 1,
    };
    check(lp, 1);
}

#[test]
fn eikonal_gradient_matches_finite_differences() {
    // Eikonal term dominant: its path (four extra SDF evaluations) is checked,
    // on every surface sample and on every second and third one. (Some
    // network seeds put a ReLU kink within the finite-difference step of a
    // near-zero weight gradient, at any stride; these seeds do not.)
    for (seed, stride) in [(2, 1), (7, 2), (4, 3)] {
        let lp = LossParams {
            bce_scale: 2.0,
            eikonal_weight: 20.0,
            eikonal_eps: 0.02,
            eikonal_stride: stride,
        };
        check(lp, seed);
    }
}

/// The surface samples `s` of each ray with `s % stride == 0`, as a batch of
/// their own.
fn every_nth_surface_sample(b: &Batch<f64>, stride: usize) -> Batch<f64> {
    let keep: Vec<usize> = (0..b.n_rays * b.surf_per_ray)
        .filter(|j| (j % b.surf_per_ray).is_multiple_of(stride))
        .collect();
    let pick = |v: &[f64]| keep.iter().map(|&j| v[j]).collect::<Vec<f64>>();
    Batch {
        surf_per_ray: b.surf_per_ray.div_ceil(stride),
        surf_x: pick(&b.surf_x),
        surf_y: pick(&b.surf_y),
        surf_t: pick(&b.surf_t),
        ..b.clone()
    }
}

/// At stride n the Eikonal term is the mean over every n-th surface sample
/// of each ray, the first included: the same value as on a batch of only
/// those samples at stride 1. The other terms still cover every sample.
#[test]
fn the_eikonal_stride_takes_the_mean_over_every_nth_surface_sample() {
    let net: Network<f64> = common::random_network(5, 12, 10, 0.0).cast();
    for (spr, stride) in [(10, 2), (10, 3), (9, 2), (4, 5)] {
        let b = batch_of(&net, 40 + spr as u64, 7, (spr, 5));
        let lp = |eikonal_stride| LossParams {
            bce_scale: 20.0,
            eikonal_weight: 0.1,
            eikonal_eps: 0.02,
            eikonal_stride,
        };
        let strided = loss::<f64>(&net, &b, &lp(stride));
        let subset = loss::<f64>(&net, &every_nth_surface_sample(&b, stride), &lp(1));
        let full = loss::<f64>(&net, &b, &lp(1));
        assert!(strided.eikonal > 0.0);
        assert_eq!(strided.eikonal, subset.eikonal, "spr {spr} stride {stride}");
        assert_ne!(strided.eikonal, full.eikonal, "spr {spr} stride {stride}");
        assert_eq!(strided.bce, full.bce);
        assert_eq!(strided.smooth_l1, full.smooth_l1);
    }
}

fn to_f32(b: &Batch<f64>) -> Batch<f32> {
    cast_batch(b, |x| x as f32)
}

/// `b` with every coordinate converted by `f` (the counts kept).
fn cast_batch<A: Copy, B>(b: &Batch<A>, f: impl Fn(A) -> B) -> Batch<B> {
    let c = |v: &[A]| v.iter().map(|x| f(*x)).collect::<Vec<B>>();
    Batch {
        n_rays: b.n_rays,
        surf_per_ray: b.surf_per_ray,
        free_per_ray: b.free_per_ray,
        surf_x: c(&b.surf_x),
        surf_y: c(&b.surf_y),
        surf_t: c(&b.surf_t),
        ray_pe: c(&b.ray_pe),
        free_x: c(&b.free_x),
        free_y: c(&b.free_y),
    }
}

/// The specialized f32 training kernel (paper sizes, used by `train`) against
/// the generic f64 path (checked above against finite differences), on the
/// same f32-representable inputs, for several ray counts (partial lane groups
/// and several chunks), with the paper's 10 + 5 samples per ray and with
/// other counts (every remainder of the kernel's blocks of 5 samples).
#[test]
fn paper_training_kernel_matches_generic_f64_gradient() {
    let cases = [
        (3u64, 3usize, 0.1, (10, 5), 1),
        (4, 45, 0.1, (10, 5), 2),
        (5, 70, 20.0, (10, 5), 1),
        (15, 70, 20.0, (10, 5), 2),
        (6, 9, 0.1, (9, 3), 2),
        (7, 11, 0.1, (8, 0), 3),
        (8, 5, 0.1, (7, 1), 1),
        (9, 4, 0.1, (6, 2), 4),
        (10, 13, 0.1, (3, 4), 2),
    ];
    for (seed, n_rays, eik_w, samples, stride) in cases {
        let lp = LossParams {
            bce_scale: 20.0,
            eikonal_weight: eik_w,
            eikonal_eps: 0.02,
            eikonal_stride: stride,
        };
        let net32 = common::random_network(seed, 12, 10, 0.0);
        let net64: Network<f64> = net32.cast();
        let b32 = to_f32(&batch_of(&net64, seed + 100, n_rays, samples));
        let b64 = cast_batch(&b32, |x| x as f64);
        assert_eq!(b64.n_rays, n_rays);
        let paper = loss_and_gradient_paper(&net32, &b32, &lp).expect("paper shape");
        // The builds for lower instruction sets give the same bits.
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let lower = common::at_lower_simd_levels(|| loss_and_gradient_paper(&net32, &b32, &lp));
        for (level, lower) in lower {
            let lower = lower.unwrap();
            assert_eq!(bits(&lower.mlp), bits(&paper.mlp), "{level:?}");
            assert_eq!(bits(&lower.grid), bits(&paper.grid), "{level:?}");
            assert_eq!(lower.loss, paper.loss, "{level:?}");
        }
        let slow = loss_and_gradient::<f64>(&net64, &b64, &lp);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-12);
        assert!(rel(paper.loss.bce, slow.loss.bce) < 1e-5, "bce");
        assert!(rel(paper.loss.smooth_l1, slow.loss.smooth_l1) < 1e-5, "sl1");
        assert!(rel(paper.loss.eikonal, slow.loss.eikonal) < 1e-4, "eik");
        let check = |a: &[f64], b: &[f64], what: &str| {
            assert_eq!(a.len(), b.len());
            let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(scale > 0.0, "{what}: all-zero reference gradient");
            let mut worst = 0.0f64;
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                let e = (x - y).abs();
                worst = worst.max(e / scale);
                assert!(
                    e <= 2e-5 * scale,
                    "{what} {i}: paper {x:e} vs generic f64 {y:e} (scale {scale:e})"
                );
            }
            eprintln!("{n_rays} rays, {what}: worst error {worst:e} of max |g|");
        };
        check(&paper.grid, &slow.grid, "grid");
        // Per layer (weights and biases), in parameter order.
        let mut k = 0;
        for (li, l) in net64.layers().iter().enumerate() {
            let n = l.w.len() + l.b.len();
            check(
                &paper.mlp[k..k + n],
                &slow.mlp[k..k + n],
                &format!("layer {li}"),
            );
            k += n;
        }
        assert_eq!(k, slow.mlp.len());
    }
}
