//! Writes the simulator's robot as a MuJoCo model (MJCF, [`skate_sim::mjcf`]), for the MuJoCo +
//! rsl_rl reference benchmark of `crates/trainer/tools/mujoco_rsl_bench.py`.
//!
//! ```sh
//! cargo run --release -p skate-sim --example mjcf -- --psi 0.7 --out /tmp/skate_go1.xml
//! ```

use clap::Parser;
use skate_sim::{Feet, RobotDescription, SimConfig, WheelAngles};

#[derive(Parser)]
#[command(about = "Write the skating robot as a MuJoCo MJCF model")]
struct Args {
    /// Wheel yaw of the X configuration (rad); the human-engineered design is 0.7.
    #[arg(long, default_value_t = 0.7)]
    psi: f32,
    /// Plain feet instead of wheels (the walking baseline).
    #[arg(long)]
    plain: bool,
    /// Where to write the model.
    #[arg(long, default_value = "skate_go1.xml")]
    out: std::path::PathBuf,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let feet = if args.plain {
        Feet::Plain
    } else {
        Feet::Wheels(WheelAngles::x_config(args.psi)?)
    };
    let xml = skate_sim::mjcf::mjcf(&RobotDescription::go1(), &SimConfig::default(), feet)?;
    std::fs::write(&args.out, xml).map_err(|e| format!("writing {}: {e}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}
