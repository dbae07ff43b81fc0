use skate_sim::*;
#[test]
fn scratch_standing() {
    let desc = RobotDescription::go1();
    let mut cfg = SimConfig::default();
    let kp: Vec<f32> = std::env::var("KP").unwrap_or("40,40,40".into()).split(',').map(|x| x.parse().unwrap()).collect();
    let kd: Vec<f32> = std::env::var("KD").unwrap_or("1,1,1".into()).split(',').map(|x| x.parse().unwrap()).collect();
    cfg.control.kp = [kp[0],kp[1],kp[2]]; cfg.control.kd = [kd[0],kd[1],kd[2]];
        cfg.physics.solver_iterations = std::env::var("IT").map(|x| x.parse().unwrap()).unwrap_or(4);
    let mut w = RobotWorld::new(&desc, &cfg, Feet::Wheels(WheelAngles::x_config(0.3))).unwrap();
    println!("mass {} nominal {}", w.mass(), w.nominal_height());
    let target = *w.default_q();
    let t0 = std::time::Instant::now();
    for s in 0..500 {
        let st = w.step(&target);
        if s % 125 == 0 {
            let b = w.base();
            let mut q = [0.0; 12]; let mut qd = [0.0; 12];
            w.joint_state(&mut q, &mut qd);
            let pd: Vec<f32> = (0..3).map(|k| cfg.control.kp[k]*(target[k]-q[k]) - cfg.control.kd[k]*qd[k]).collect();
            println!("t={:.2} pos={:?} q0={:?} tau2={:.1} tau={:?} pd={:?}", s as f32 * 0.02, b.position, &q[0..3], st.torque_sq, &w.last_torque()[0..3], pd);
        }
    }
    println!("elapsed per physics step {:?}", t0.elapsed() / 2000);
}
