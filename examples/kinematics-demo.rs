//! Pose, Jacobian, inverse kinematics and contact force of the STRAS-like endoscope with
//! its OCT arm, printed for one configuration, and a figure of a few configurations.
//!
//! ```text
//! cargo run --release --example kinematics-demo
//! cargo run --release --example kinematics-demo -- --beta-a-deg 65 --beta-e-deg 20 --force-mn 80
//! cargo run --release --example kinematics-demo -- --figure docs/img/kinematics.png --overwrite
//! ```

mod common;

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use common::plot::{Axes, BLACK, CYCLE, Canvas, GREY, WHITE};
use oct_core::params::in_range;
use oct_robot_kinematics::contact::{ContactParams, SOFT_PHANTOM_MODULUS, STIFF_PHANTOM_MODULUS};
use oct_robot_kinematics::ik::IkParams;
use oct_robot_kinematics::serial::joint;
use oct_robot_kinematics::{ArmMount, ArmParams, AxialDrive, ContinuumModel, EndoscopeParams, EndoscopeWithArm};

#[derive(Parser)]
#[command(about = "Continuum kinematics of the endoscope and its compliant OCT arm")]
struct Args {
    /// OCT arm bending beta_a (degrees).
    /// [range: -180 to 180]
    #[arg(long, value_parser = in_range::<f64>(-180.0, 180.0), default_value_t = 39.0)]
    beta_a_deg: f64,
    /// Main endoscope bending beta_e (degrees).
    /// [range: -180 to 180]
    #[arg(long, value_parser = in_range::<f64>(-180.0, 180.0), default_value_t = 0.0)]
    beta_e_deg: f64,
    /// Bending plane of the endoscope eta_e (degrees).
    /// [range: -180 to 180]
    #[arg(long, value_parser = in_range::<f64>(-180.0, 180.0), default_value_t = 0.0)]
    eta_e_deg: f64,
    /// Arm translation t_k (mm).
    /// [range: -1000 to 1000]
    #[arg(long, value_parser = in_range::<f64>(-1000.0, 1000.0), default_value_t = 0.0)]
    translation_mm: f64,
    /// Contact force on the probe tip (mN).
    /// [range: -1000 to 1000]
    #[arg(long, value_parser = in_range::<f64>(-1000.0, 1000.0), default_value_t = 0.0)]
    force_mn: f64,
    /// How the arm sits on the endoscope: `channel` (physical) or `thesis` (eq. as printed).
    #[arg(long, default_value = "channel")]
    mount: ArmMount,
    /// Where to write the figure (default: kinematics.png in a new kinematics-out folder).
    #[arg(long)]
    figure: Option<PathBuf>,
    /// Allow --figure to replace an existing file.
    #[arg(long)]
    overwrite: bool,
}

fn robot(mount: ArmMount, force: f64) -> Result<EndoscopeWithArm, oct_robot_kinematics::Error> {
    let arm = ArmParams::stras().build()?.with_tip_force(force)?;
    EndoscopeWithArm::endoscope_with_arm(EndoscopeParams::stras().build()?, arm, mount)
}

fn main() {
    common::exit_on_error(real_main());
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let (mount, force) = (args.mount, args.force_mn * 1e-3);
    let r = robot(mount, force)?;
    let mut q = r.home();
    q[joint::BETA_E] = args.beta_e_deg.to_radians();
    q[joint::ETA_E] = args.eta_e_deg.to_radians();
    q[joint::BETA_A] = args.beta_a_deg.to_radians();
    q[joint::T_K] = args.translation_mm * 1e-3;
    // A configuration outside the joints' limits is refused, naming the option: the model's
    // pose there is an extrapolation the robot cannot reach.
    let given = [
        ("--beta-e-deg", joint::BETA_E, args.beta_e_deg, "degrees", 180.0 / std::f64::consts::PI),
        ("--eta-e-deg", joint::ETA_E, args.eta_e_deg, "degrees", 180.0 / std::f64::consts::PI),
        ("--beta-a-deg", joint::BETA_A, args.beta_a_deg, "degrees", 180.0 / std::f64::consts::PI),
        ("--translation-mm", joint::T_K, args.translation_mm, "mm", 1e3),
    ];
    for (flag, k, v, unit, scale) in given {
        let j = &r.joints()[k];
        if !j.contains(q[k]) {
            return Err(format!(
                "{flag} {v}: outside the {} joint's limits, {:.1} to {:.1} {unit}",
                j.name,
                j.min * scale,
                j.max * scale
            )
            .into());
        }
    }
    println!("STRAS-like endoscope + OCT arm ({} mount), tip force {:.1} mN", args.mount, args.force_mn);
    println!("joints:");
    for (v, j) in q.iter().zip(r.joints()) {
        if !j.contains(*v) {
            eprintln!("warning: {} = {v:.4} is outside its limits [{:.4}, {:.4}]", j.name, j.min, j.max);
        }
        let (val, unit) = j.readable(*v);
        println!("  {:8} = {val:9.3} {unit}", j.name);
    }
    let mut act = vec![0.0; r.actuator_count()];
    r.actuators_from_joints(&q, &mut act)?;
    println!(
        "actuators: endoscope tendons dl_x {:.3} mm, dl_y {:.3} mm; arm cable dl_a {:.3} mm",
        act[2] * 1e3,
        act[3] * 1e3,
        act[4] * 1e3
    );

    let state = r.tip_state(&q)?;
    println!("OCT probe tip in F^0:");
    for line in state.pose.to_string().lines() {
        println!("  {line}");
    }
    println!(
        "axial sensitivity dT0[0]: {:.4} mm per deg of beta_a, {:.4} mm per deg of beta_e, {:.4} mm per mN of force",
        state.jacobian.linear(joint::BETA_A)[0] * 1e3 * 1f64.to_radians(),
        state.jacobian.linear(joint::BETA_E)[0] * 1e3 * 1f64.to_radians(),
        r.tip_compliance(&q)?[0]
    );

    let opts = IkParams::default();
    let x0 = state.pose.translation[0];
    println!("follow the tissue 1 mm further out (T0[0] + 1 mm):");
    for (name, drive) in [("arm", AxialDrive::Arm), ("endoscope", AxialDrive::Endoscope), ("both", AxialDrive::Both)] {
        let t = Instant::now();
        let reps = 1000;
        let mut sol = r.solve_axial(&q, x0 + 1e-3, drive, None, &opts);
        for _ in 1..reps {
            sol = r.solve_axial(&q, x0 + 1e-3, drive, None, &opts);
        }
        let us = t.elapsed().as_secs_f64() / reps as f64 * 1e6;
        match sol {
            Ok(s) => println!(
                "  by {name:9}: beta_a {:7.3} deg, beta_e {:7.3} deg, {} iterations, residual {:.1e} m, {us:.2} us",
                s.joints[joint::BETA_A].to_degrees(),
                s.joints[joint::BETA_E].to_degrees(),
                s.iterations,
                s.residual
            ),
            Err(e) => println!("  by {name:9}: {e}"),
        }
    }

    println!("contact force (peak-indentation law, 10 mm thick phantom, 10 mm axial contact; assumed):");
    for (label, e) in [("soft 26.25 kPa", SOFT_PHANTOM_MODULUS), ("stiff 569.2 kPa", STIFF_PHANTOM_MODULUS)] {
        let m = ContactParams::stras(e).build()?;
        let forces: Vec<String> = [0.02, 0.05, 0.1, 0.2]
            .iter()
            .map(|&d| format!("delta {d:.2}: {:7.2} mN", m.force(d * m.circumference()).unwrap() * 1e3))
            .collect();
        println!("  {label:16} {}", forces.join(", "));
    }

    let path = match args.figure {
        Some(p) if p.exists() && !args.overwrite => {
            return Err(format!("{} exists; pass --overwrite", p.display()).into());
        }
        Some(p) => {
            p.parent().filter(|d| !d.as_os_str().is_empty()).map(std::fs::create_dir_all).transpose()?;
            p
        }
        None => oct_core::io::fresh_dir("kinematics-out")?.join("kinematics.png"),
    };
    figure(&path, mount)?;
    println!("wrote {}", path.display());
    Ok(())
}

fn figure(path: &std::path::Path, mount: ArmMount) -> Result<(), Box<dyn std::error::Error>> {
    let mut c = Canvas::new(1300, 560, WHITE);
    // Panel 1: the arm in F^ET, horizontal = y (along the arm), vertical = x (towards tissue).
    let a1 = Axes { left: 80.0, top: 50.0, width: 520.0, height: 440.0, x: (-2.0, 28.0), y: (-2.0, 23.4) };
    a1.draw(&mut c, "OCT ARM IN F^ET", "Y ALONG THE ARM (MM)", "X TOWARDS TISSUE (MM)");
    let arm = ArmParams::stras().build()?;
    for (k, deg) in [13.0f64, 39.0, 65.0].into_iter().enumerate() {
        let q = [deg.to_radians(), 0.0, 0.0];
        for (f, dash) in [(0.0, None), (0.1, Some((6.0, 4.0)))] {
            let loaded = arm.with_tip_force(f)?;
            let pts: Vec<(f64, f64)> = loaded.backbone(&q, 40)?.iter().map(|p| (p[1] * 1e3, p[0] * 1e3)).collect();
            let n = pts.len();
            // Continuum part thick, probe thinner, compliance step dashed.
            a1.polyline(&mut c, &pts[..n - 2], CYCLE[k], 3.0, dash);
            a1.polyline(&mut c, &pts[n - 3..n - 1], CYCLE[k], 2.0, dash);
            if f > 0.0 {
                a1.polyline(&mut c, &pts[n - 2..], CYCLE[k], 1.0, Some((3.0, 3.0)));
            }
            let (x, y) = a1.px(pts[n - 1].0, pts[n - 1].1);
            c.disc(x, y, 3.0, if f > 0.0 { GREY } else { CYCLE[k] });
        }
        let cable = arm.cable_from_bending(deg.to_radians()) * 1e3;
        a1.legend(&mut c, k, &format!("BETA_A {deg:.0}° ({cable:.0} MM CABLE)"), CYCLE[k], None);
    }
    a1.legend(&mut c, 3, "UNDER 100 MN, K_A 60 N/M", BLACK, Some((6.0, 4.0)));

    // Panel 2: endoscope + arm in F^0, horizontal = z (endoscope axis), vertical = x.
    let a2 = Axes { left: 740.0, top: 50.0, width: 520.0, height: 440.0, x: (-5.0, 115.0), y: (-20.0, 81.5) };
    a2.draw(&mut c, "ENDOSCOPE + ARM IN F^0", "Z ALONG THE ENDOSCOPE (MM)", "X (MM)");
    let r = robot(mount, 0.0)?;
    for (k, deg) in [0.0f64, 20.0, 40.0].into_iter().enumerate() {
        let mut q = r.home();
        q[joint::BETA_E] = deg.to_radians();
        q[joint::BETA_A] = 39f64.to_radians();
        let (endo, arm) = r.backbones(&q, 40, 30)?;
        let zx = |pts: Vec<[f64; 3]>| pts.iter().map(|p| (p[2] * 1e3, p[0] * 1e3)).collect::<Vec<_>>();
        let (endo, arm_pts) = (zx(endo), zx(arm));
        a2.polyline(&mut c, &endo, GREY, 9.0, None);
        a2.polyline(&mut c, &endo, CYCLE[k], 2.0, None);
        a2.polyline(&mut c, &arm_pts, CYCLE[k], 2.0, None);
        let tip = arm_pts[arm_pts.len() - 1];
        let (x, y) = a2.px(tip.0, tip.1);
        c.disc(x, y, 3.5, CYCLE[k]);
        a2.legend(&mut c, k, &format!("BETA_E {deg:.0}°, BETA_A 39°"), CYCLE[k], None);
    }
    c.text(80.0, 530.0, "LINEAR PROBE COMPLIANCE MOVES THE TIP ALONG THE PROBE NORMAL (EQ. 4.1); LENGTHS: STRAS-LIKE DEFAULTS, SEE DOCS/KINEMATICS.MD", BLACK, 1);
    c.save(path)?;
    Ok(())
}
