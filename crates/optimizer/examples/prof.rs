use std::time::Instant;
use skate_bo::*;
use skate_bo::sobol::Sobol;
fn main() {
    let d = 2; let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let sob = Sobol::new(d, 99).unwrap();
    let x: Vec<Vec<f64>> = sob.points(0, n);
    let y: Vec<f64> = x.iter().map(|v| (3.0*v[0]).sin() + (3.0*v[1]+1.0).sin()).collect();
    let bounds = vec![(0.0,1.0); d];
    let cfg = GpConfig::default();
    let t = Instant::now();
    let gp = Gp::fit(&bounds, &x, &y, None, &cfg, None, 1).unwrap();
    println!("fit+posterior {:.3}", t.elapsed().as_secs_f64());
    let h = gp.hyper().clone();
    let t = Instant::now();
    let gp2 = Gp::with_hyper(&bounds, &x, &y, None, cfg.kernel, h.clone()).unwrap();
    println!("posterior only {:.3}", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let ys: Vec<f64> = y.iter().map(|v| v - 0.0).collect();
    let _ = skate_bo::gp::fit_hyper(&gp2.posterior().train_x().to_vec(), &ys, &vec![0.0; n], &cfg, Some(&h), &mut rng).unwrap();
    println!("fit_hyper warm {:.3}", t.elapsed().as_secs_f64());
    let pts = Sobol::new(d, 5).unwrap().points(0, 1024);
    let t = Instant::now();
    let _ = gp2.posterior().predict_batch(&pts);
    println!("batch 1024 {:.3}", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let mut g = vec![0.0; d];
    let mut g2 = vec![0.0; d];
    for p in pts.iter().take(100) { gp2.posterior().predict_with_grad(p, &mut g, &mut g2); }
    println!("100 grad evals {:.3}", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let res = skate_bo::optimize::maximize(gp2.posterior(), &Acquisition::LogEi{best: -2.0}, &AcqOptConfig::default(), &[], 3);
    println!("maximize {:.3} {}", t.elapsed().as_secs_f64(), res.refined.len());
}
