//! The arm model against closed forms (a pendulum, a two-link planar arm) and its URDF
//! errors. pinocchio is the reference for general chains (`tests/test_arm.py`).

use super::*;
use std::path::Path;

const PENDULUM: &str = r#"<robot name="p"><link name="base"/>
  <joint name="j" type="revolute"><parent link="base"/><child link="rod"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="1"/>
    <dynamics damping="0.3"/></joint>
  <link name="rod"><inertial><origin xyz="0.25 0 0"/><mass value="2"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.04"/></inertial></link>
</robot>"#;

fn model(text: &str) -> ArmModel {
    ArmModel::new(urdf::parse(text, "<test>").expect("parses"))
}

#[test]
fn pendulum_matches_closed_form() {
    let mut m = model(PENDULUM);
    let (mass, c, iyy, g) = (2.0, 0.25, 0.04, 9.81);
    let q = 0.7;
    let mut mm = [0.0];
    m.mass_matrix(&[q], &mut mm).unwrap();
    assert!((mm[0] - (iyy + mass * c * c)).abs() < 1e-14);
    // rotating +q about +y turns the rod from +x towards −z: gravity pulls it further, so
    // the holding torque is −m g c cos q
    let mut tau = [0.0];
    m.gravity(&[q], &mut tau).unwrap();
    assert!((tau[0] + mass * g * c * q.cos()).abs() < 1e-13);
    let mut b = [0.0];
    m.bias(&[q], &[3.0], &mut b).unwrap();
    assert!((b[0] - tau[0]).abs() < 1e-13, "one joint: no Coriolis term");
}

#[test]
fn two_link_planar_matches_textbook() {
    // point-like links (tiny inertia) of masses m1, m2 at distances c1, c2 along links of
    // length l1: M11 = I1 + I2 + m1 c1² + m2 (l1² + c2² + 2 l1 c2 cos q2), M12 = I2 + m2
    // (c2² + l1 c2 cos q2), M22 = I2 + m2 c2² (Spong, Hutchinson & Vidyasagar, Sec. 7.3)
    let text = r#"<robot name="two"><link name="base"/>
      <joint name="a" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/></joint>
      <link name="l1"><inertial><origin xyz="0.2 0 0"/><mass value="3"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
      <joint name="b" type="continuous"><parent link="l1"/><child link="l2"/>
        <origin xyz="0.4 0 0"/><axis xyz="0 1 0"/></joint>
      <link name="l2"><inertial><origin xyz="0.15 0 0"/><mass value="1.5"/>
        <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
    </robot>"#;
    let mut m = model(text);
    let (m1, m2, c1, c2, l1, i1, i2) = (3.0, 1.5, 0.2, 0.15, 0.4, 0.02, 0.01);
    let q = [0.4, -1.1];
    let mut mm = [0.0; 4];
    m.mass_matrix(&q, &mut mm).unwrap();
    let cq = q[1].cos();
    let expect = [
        i1 + i2 + m1 * c1 * c1 + m2 * (l1 * l1 + c2 * c2 + 2.0 * l1 * c2 * cq),
        i2 + m2 * (c2 * c2 + l1 * c2 * cq),
        i2 + m2 * (c2 * c2 + l1 * c2 * cq),
        i2 + m2 * c2 * c2,
    ];
    for (a, b) in mm.iter().zip(expect) {
        assert!((a - b).abs() < 1e-14, "{mm:?} vs {expect:?}");
    }
    // rnea(q, dq, ddq) = M ddq + b(q, dq), and forward dynamics inverts it
    let (dq, ddq) = ([0.8, -0.5], [1.2, 0.3]);
    let (mut tau, mut b, mut back) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    m.rnea(&q, &dq, &ddq, &mut tau).unwrap();
    m.bias(&q, &dq, &mut b).unwrap();
    for r in 0..2 {
        let mddq = mm[2 * r] * ddq[0] + mm[2 * r + 1] * ddq[1];
        assert!((tau[r] - mddq - b[r]).abs() < 1e-13);
    }
    m.forward_dynamics(&q, &dq, &tau, &mut back).unwrap();
    assert!((back[0] - ddq[0]).abs() < 1e-12 && (back[1] - ddq[1]).abs() < 1e-12);
}

#[test]
fn damped_pendulum_settles_where_gravity_is_held() {
    // at rest under a held torque τ0 = g(q*) = −m g c cos q*: from q = 0 the pendulum
    // settles at q* through the URDF's damping
    let m = model(PENDULUM);
    let target = 0.5f64;
    let tau0 = -2.0 * 9.81 * 0.25 * target.cos();
    let mut sim = ArmSim::new(m, &[0.0]).unwrap();
    for _ in 0..60_000 {
        sim.step(&[tau0], 1e-3).unwrap();
    }
    assert!((sim.q()[0] - target).abs() < 1e-6, "{}", sim.q()[0]);
    assert!(sim.dq()[0].abs() < 1e-6);
}

fn error_of(text: &str) -> String {
    urdf::parse(text, "arm.urdf").unwrap_err().to_string()
}

#[test]
fn urdf_errors_name_file_and_element() {
    let no_inertia = PENDULUM
        .replace("<inertial>", "<x>")
        .replace("</inertial>", "</x>");
    let e = error_of(&no_inertia);
    assert!(
        e.starts_with("arm.urdf: <link name=\"rod\">: has no <inertial>"),
        "{e}"
    );
    let prismatic = PENDULUM.replace("type=\"revolute\"", "type=\"prismatic\"");
    assert!(
        error_of(&prismatic).contains("<joint name=\"j\">: type=\"prismatic\" is not supported")
    );
    let cycle = PENDULUM.replace(
        "</robot>",
        r#"<joint name="k" type="fixed"><parent link="rod"/><child link="base"/></joint></robot>"#,
    );
    assert!(
        error_of(&cycle).contains("closed chain"),
        "{}",
        error_of(&cycle)
    );
    let e = ArmModel::from_urdf(Path::new("/nonexistent/arm.urdf")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/arm.urdf"));
}

#[test]
fn bad_arguments_are_named() {
    let mut m = model(PENDULUM);
    let mut out = [0.0];
    let e = m.gravity(&[f64::NAN], &mut out).unwrap_err().to_string();
    assert!(
        e.starts_with("q is [NaN] (holds NaN); expected finite values"),
        "{e}"
    );
    let mut sim = ArmSim::new(m, &[0.0]).unwrap();
    assert!(sim
        .step(&[0.0, 1.0], 1e-3)
        .unwrap_err()
        .to_string()
        .starts_with("tau is"));
    assert!(sim
        .step(&[0.0], 0.0)
        .unwrap_err()
        .to_string()
        .starts_with("h is 0"));
}

#[test]
fn model_file_round_trip_and_errors() {
    let doc = serde_json::json!({
        "format": "extender-arm", "version": 1, "urdf": PENDULUM,
        "gravity": [0.0, 0.0, -1.62], "q0": [0.2], "alpha": 0.1,
    });
    let f = model_file::parse(doc.to_string().as_bytes(), "m.json").unwrap();
    assert_eq!(f.q0, vec![0.2]);
    assert_eq!(f.model.gravity_vector(), [0.0, 0.0, -1.62]);
    let mut bad = doc.clone();
    bad["q0"] = serde_json::json!([0.2, 0.1]);
    let e = model_file::parse(bad.to_string().as_bytes(), "m.json")
        .unwrap_err()
        .to_string();
    assert_eq!(e, "m.json: \"q0\": has 2 values; expected 1");
    bad["version"] = serde_json::json!(2);
    let e = model_file::parse(bad.to_string().as_bytes(), "m.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected \"extender-arm\", 1"), "{e}");
    let text = r#"{"format": "extender-arm", "format": "x"}"#;
    assert!(model_file::parse(text.as_bytes(), "m.json").is_err());
}

#[test]
fn model_file_carries_the_designs_person() {
    let mut doc = serde_json::json!({
        "format": "extender-arm", "version": 1, "urdf": PENDULUM,
        "gravity": [0.0, 0.0, -9.81], "q0": [0.2],
    });
    assert_eq!(
        model_file::parse(doc.to_string().as_bytes(), "m.json")
            .unwrap()
            .human,
        None
    );
    doc["human"] = serde_json::json!({
        "mass": [2.5, 2.5, 0.01], "damping": [50.0, 50.0, 0.5], "stiffness": [200.0, 200.0, 5.0],
    });
    let h = model_file::parse(doc.to_string().as_bytes(), "m.json")
        .unwrap()
        .human
        .unwrap();
    assert_eq!(
        (h.mass, h.damping, h.stiffness),
        ([2.5, 2.5, 0.01], [50.0, 50.0, 0.5], [200.0, 200.0, 5.0])
    );
    doc["human"]["mass"] = serde_json::json!([2.5, 0.0, 0.01]);
    let e = model_file::parse(doc.to_string().as_bytes(), "m.json")
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "m.json: \"human\".\"mass\": is [2.5, 0.0, 0.01]; expected values > 0"
    );
    doc["human"]["mass"] = serde_json::json!([2.5, 2.5]);
    let e = model_file::parse(doc.to_string().as_bytes(), "m.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"human\".\"mass\": is missing or not 3 finite numbers"),
        "{e}"
    );
}

/// A random planar chain of `n` joints (seeded): placements translated in 3-D and
/// turned about y, axes ±y, bodies with off-diagonal inertias (a turned centre-of-mass
/// frame) and centres of mass off the plane.
fn planar_chain(n: usize, rng: &mut crate::testing::Lcg) -> String {
    let mut r = || rng.centered();
    let mut s = String::from(r#"<robot name="p"><link name="l0"/>"#);
    for i in 1..=n {
        let sign = if r() > 0.0 { 1 } else { -1 };
        s += &format!(
            r#"<joint name="j{i}" type="revolute"><parent link="l{}"/><child link="l{i}"/>
            <origin xyz="{} {} {}" rpy="0 {} 0"/><axis xyz="0 {sign} 0"/></joint>
            <link name="l{i}"><inertial><origin xyz="{} {} {}" rpy="{} {} {}"/>
            <mass value="{}"/><inertia ixx="{}" ixy="0" ixz="0" iyy="{}" iyz="0" izz="{}"/>
            </inertial></link>"#,
            i - 1,
            0.6 * r(),
            0.2 * r(),
            0.6 * r(),
            6.0 * r(),
            0.4 * r(),
            0.1 * r(),
            0.4 * r(),
            3.0 * r(),
            3.0 * r(),
            3.0 * r(),
            2.0 + 2.0 * r(),
            0.02 + 0.02 * r(),
            0.03 + 0.02 * r(),
            0.04 + 0.02 * r(),
        );
    }
    s += &format!(
        r#"<joint name="tool" type="fixed"><parent link="l{n}"/><child link="tip"/>
        <origin xyz="{} 0.05 {}" rpy="0 {} 0"/></joint><link name="tip"/>"#,
        0.3 * r(),
        0.3 * r(),
        6.0 * r()
    );
    s + "</robot>"
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1e-300f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

#[test]
fn planar_path_matches_general_path() {
    // 1e-12 relative: both paths compute the same Featherstone recursions, the planar one
    // without the products by the structural zeros; they differ by rounding only
    // (observed 3.4e-14 with this seed), so 1e-12 leaves a wide margin yet catches any wrong term (a
    // dropped Coriolis product changes b by O(1)).
    let mut rng = crate::testing::Lcg::new(0x5eed_a4b1);
    let mut worst = 0.0f64;
    for n in 1..=planar::PLANAR_MAX {
        let text = planar_chain(n, &mut rng);
        let mut fast = model(&text);
        assert!(fast.is_planar(), "{n} joints: not taken as planar");
        let mut slow = fast.clone();
        assert!(!slow.set_planar(false));
        for m in [&mut fast, &mut slow] {
            m.set_gravity([1.3, -0.7, -9.81]).unwrap(); // gravity along y moves nothing
        }
        for _ in 0..20 {
            let mut v = |s: f64| (0..n).map(|_| s * rng.centered()).collect::<Vec<_>>();
            let (q, dq, ddq, tau) = (v(6.0), v(8.0), v(20.0), v(40.0));
            let mut pair = |f: &mut dyn FnMut(&mut ArmModel, &mut [f64]), len: usize| {
                let (mut a, mut b) = (vec![0.0; len], vec![0.0; len]);
                f(&mut fast, &mut a);
                f(&mut slow, &mut b);
                worst = worst.max(rel_err(&a, &b));
            };
            pair(&mut |m, o| m.rnea(&q, &dq, &ddq, o).unwrap(), n);
            pair(&mut |m, o| m.bias(&q, &dq, o).unwrap(), n);
            pair(&mut |m, o| m.gravity(&q, o).unwrap(), n);
            pair(&mut |m, o| m.mass_matrix(&q, o).unwrap(), n * n);
            pair(&mut |m, o| m.forward_dynamics(&q, &dq, &tau, o).unwrap(), n);
        }
    }
    println!("planar vs general, worst relative difference: {worst:e}");
    assert!(worst < 1e-12, "planar vs general: {worst:e}");
}

#[test]
fn planar_path_is_taken_only_for_planar_chains() {
    let mut rng = crate::testing::Lcg::new(7);
    let text = planar_chain(3, &mut rng);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/arm3.urdf");
    assert!(ArmModel::from_urdf(&path).unwrap().is_planar());
    // an axis off y, or a placement rolled about x, leaves the general path
    let tilted = text.replacen(r#"<axis xyz="0 1 0"/>"#, r#"<axis xyz="0 1 0.01"/>"#, 1);
    let tilted = tilted.replacen(r#"<axis xyz="0 -1 0"/>"#, r#"<axis xyz="0 -1 0.01"/>"#, 1);
    assert!(!model(&tilted).is_planar());
    let rolled = text.replacen(r#"rpy="0 "#, r#"rpy="0.2 "#, 1);
    assert!(!model(&rolled).is_planar());
    assert!(model(PENDULUM).is_planar());
    // a weld pitched about y between two moving joints keeps the chain planar (the
    // composed placement is still exactly a rotation about y): tests/test_arm.py's PLANAR
    let welded = r#"<robot name="w"><link name="base"/>
      <joint name="a" type="continuous"><parent link="base"/><child link="l1"/>
        <origin xyz="0.1 -0.05 0.2" rpy="0 0.4 0"/><axis xyz="0 1 0"/></joint>
      <link name="l1"><inertial><mass value="2"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
      <joint name="weld" type="fixed"><parent link="l1"/><child link="l1b"/>
        <origin xyz="0.2 0.02 0.05" rpy="0 0.7 0"/></joint>
      <link name="l1b"><inertial><mass value="0.8"/>
        <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.005"/></inertial></link>
      <joint name="b" type="continuous"><parent link="l1b"/><child link="l2"/>
        <origin xyz="0.05 0.1 -0.1" rpy="0 -1.2 0"/><axis xyz="0 -1 0"/></joint>
      <link name="l2"><inertial><mass value="1"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
    </robot>"#;
    assert!(model(welded).is_planar());
    // a non-planar chain still agrees with itself through the general path
    let mut m = model(&rolled);
    let mut out = [0.0; 3];
    m.forward_dynamics(&[0.1, 0.2, 0.3], &[0.0; 3], &[0.0; 3], &mut out)
        .unwrap();
    assert!(out.iter().all(|v| v.is_finite()));
}

#[test]
fn planar_kinematics_match_general_kinematics() {
    // (x, z, θ), their rates and J from x-z poses against the 3-D compositions, on random
    // planar chains with a turned tool; 1e-12 relative for the reason above (observed
    // ~1e-15: the same products less the structural zeros).
    let mut rng = crate::testing::Lcg::new(0x4b1e);
    let mut worst = 0.0f64;
    for n in 1..=planar::PLANAR_MAX {
        let desc = urdf::parse(&planar_chain(n, &mut rng), "<test>").unwrap();
        let mut fast = kinematics::PlanarKinematics::new(&desc, "<test>").unwrap();
        assert!(fast.is_planar(), "{n} joints: not taken as planar");
        let mut slow = fast.clone();
        assert!(!slow.set_planar(false));
        let (mut a, mut b) = (fast.state(), slow.state());
        for _ in 0..20 {
            let mut v = |s: f64| (0..n).map(|_| s * rng.centered()).collect::<Vec<_>>();
            let (q, dq) = (v(6.0), v(8.0));
            fast.eval(&q, &dq, &mut a);
            slow.eval(&q, &dq, &mut b);
            let flat = |t: &kinematics::TaskState| {
                let mut f = [t.x, t.xd].concat();
                f.extend(t.jac.iter().flatten());
                f
            };
            worst = worst.max(rel_err(&flat(&a), &flat(&b)));
        }
    }
    println!("planar vs general kinematics, worst relative difference: {worst:e}");
    assert!(worst < 1e-12, "planar vs general kinematics: {worst:e}");
}

#[test]
fn model_file_reads_the_schedule_and_refuses_a_bad_one() {
    let mut doc = serde_json::json!({
        "format": "extender-arm", "version": 1, "urdf": PENDULUM,
        "gravity": [0.0, 0.0, -9.81], "q0": [0.2],
        "schedule": {"rule": "nearest", "poses": [[0.2], [0.6]],
                     "controllers": ["controller_pose0.json", "sub/controller_pose1.json"]},
    });
    let parse = |d: &serde_json::Value| model_file::parse(d.to_string().as_bytes(), "m.json");
    let s = parse(&doc).unwrap().schedule.unwrap();
    assert_eq!(s.poses, vec![vec![0.2], vec![0.6]]);
    assert_eq!(
        s.controllers[1],
        std::path::PathBuf::from("sub/controller_pose1.json")
    );
    // from_path: the files relative to the model file's directory
    let dir = std::env::temp_dir().join(format!("extender-sched-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("arm_model.json");
    std::fs::write(&path, doc.to_string()).unwrap();
    let s = model_file::from_path(&path).unwrap().schedule.unwrap();
    assert_eq!(s.controllers[1], dir.join("sub/controller_pose1.json"));
    std::fs::remove_dir_all(&dir).unwrap();
    let err = |d: &serde_json::Value| parse(d).unwrap_err().to_string();
    let good = doc.clone();
    doc["schedule"]["controllers"] = serde_json::json!(["controller_pose0.json"]);
    assert_eq!(
        err(&doc),
        "m.json: \"schedule\".\"controllers\": has 1 files for 2 poses; expected one controller file per pose (and at least one)"
    );
    let mut doc = good.clone();
    doc["schedule"]["poses"] = serde_json::json!([[0.2], [0.6, 0.1]]);
    assert_eq!(
        err(&doc),
        "m.json: \"schedule\".\"poses\": [1] is [0.6,0.1]; expected 1 finite joint angles, rad (one per joint of the model)"
    );
    let mut doc = good.clone();
    doc["schedule"]["rule"] = serde_json::json!("linear");
    assert!(
        err(&doc).contains("is Some(\"linear\"); expected \"nearest\""),
        "{}",
        err(&doc)
    );
    let mut doc = good;
    doc["schedule"]["controllers"] = serde_json::json!([1, 2]);
    assert!(
        err(&doc).contains("\"controllers\": is missing or not an array of strings"),
        "{}",
        err(&doc)
    );
}
