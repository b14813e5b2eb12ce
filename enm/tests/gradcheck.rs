//! Analytic gradients (f64 path) against central finite differences, for the
//! grid features and every layer's weights and biases, with the Eikonal path.

mod common;

use enm::net::{Network, positional_encoding};
use enm::train::{Batch, LossParams, loss, loss_and_gradient};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

fn batch(net: &Network<f64>, seed: u64) -> Batch<f64> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut u = move || (rng.next_u32() >> 8) as f64 / 16_777_216.0;
    let (n_rays, spr, fpr) = (3, 10, 5);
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
    };
    check(lp, 1);
}

#[test]
fn eikonal_gradient_matches_finite_differences() {
    // Eikonal term dominant: its path (four extra SDF evaluations) is checked.
    let lp = LossParams {
        bce_scale: 2.0,
        eikonal_weight: 20.0,
        eikonal_eps: 0.02,
    };
    check(lp, 2);
}
