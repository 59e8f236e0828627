//! The EOS, Hugoniot and materials calculators, driven through the binary.

mod common;
use common::{assert_one_line_error, ejecta, ejecta_ok, scratch};

#[test]
fn eos_prints_header_and_one_row_per_pair() {
    let s = ejecta_ok(&["eos", "polycarbonate", "--rho-kg-m3", "1194,1500", "--u-mj-kg", "0,1"]);
    let lines: Vec<&str> = s.lines().collect();
    assert_eq!(lines[0], "rho_kg_m3,u_j_kg,p_pa,c_m_s");
    assert_eq!(lines.len(), 3);
    // At the reference state P = 0 and c = sqrt(A/rho0).
    let f: Vec<f64> = lines[1].split(',').map(|x| x.parse().unwrap()).collect();
    assert_eq!(f[2], 0.0);
    assert!((f[3] - (9.2e9f64 / 1194.0).sqrt()).abs() < 1e-3);
}

#[test]
fn hugoniot_forward_inverse_and_impact_agree() {
    let fwd = ejecta_ok(&["hugoniot", "polycarbonate", "--up-km-s", "1.78"]);
    assert_eq!(fwd.lines().next().unwrap(), "up_km_s,us_km_s,p_gpa,rho_kg_m3,u_mj_kg");
    let imp = ejecta_ok(&["hugoniot", "polycarbonate", "--impact-km-s", "3.56"]);
    assert_eq!(fwd.lines().nth(1), imp.lines().nth(1), "planar impact is u_p = v/2");
    let p: f64 = fwd.lines().nth(1).unwrap().split(',').nth(2).unwrap().parse().unwrap();
    let inv = ejecta_ok(&["hugoniot", "polycarbonate", "--p-gpa", &p.to_string()]);
    let up: f64 = inv.lines().nth(1).unwrap().split(',').next().unwrap().parse().unwrap();
    assert!((up - 1.78).abs() < 1e-5, "inverse gave u_p = {up}");
}

#[test]
fn materials_lists_builtins_and_user_file() {
    let s = ejecta_ok(&["materials"]);
    for name in ["polycarbonate", "basalt", "granite", "iron", "water_ice"] {
        assert!(s.lines().any(|l| l.starts_with(&format!("{name},"))), "{name} missing");
    }
    let dir = scratch("materials_file");
    let path = dir.join("mine.toml");
    std::fs::write(
        &path,
        "[[material]]\nname = \"dunite\"\neos = \"tillotson\"\nsource = \"test\"\n\
         rho0_kg_m3 = 3320\na = 0.5\nb = 1.5\nA_gpa = 130\nB_gpa = 49\nE0_mj_kg = 550\n\
         alpha = 5\nbeta = 5\nEiv_mj_kg = 4.5\nEcv_mj_kg = 15\n",
    )
    .unwrap();
    let s = ejecta_ok(&["--materials", path.to_str().unwrap(), "materials"]);
    assert!(s.lines().any(|l| l.starts_with("dunite,tillotson,3320")));
    let s = ejecta_ok(&["hugoniot", "dunite", "--up-km-s", "1", "--materials", path.to_str().unwrap()]);
    assert_eq!(s.lines().count(), 2);
}

#[test]
fn bad_input_gives_one_line_errors() {
    assert_one_line_error(
        &ejecta(&["eos", "unobtainium", "--rho-kg-m3", "1", "--u-mj-kg", "0"]),
        &["unobtainium", "polycarbonate"],
    );
    assert_one_line_error(
        &ejecta(&["eos", "polycarbonate", "--rho-kg-m3", "-5", "--u-mj-kg", "0"]),
        &["--rho-kg-m3", "positive", "-5"],
    );
    assert_one_line_error(
        &ejecta(&["eos", "polycarbonate", "--rho-kg-m3", "abc", "--u-mj-kg", "0"]),
        &["abc", "--rho-kg-m3"],
    );
    assert_one_line_error(&ejecta(&["hugoniot", "polycarbonate", "--up-km-s", "-1"]), &["--up-km-s", "positive"]);
    assert_one_line_error(&ejecta(&["--materials", "/nonexistent/m.toml", "materials"]), &["/nonexistent/m.toml"]);
    // A negative value is a value: what is wrong with it is named.
    let g = ejecta(&["analyze", "image", "/nonexistent", "--t-us", "3", "--gamma", "-1"]);
    assert_one_line_error(&g, &["--gamma", "-1"]);
    // A state whose pressure overflows prints no table, and names the state.
    let inf = ejecta(&["eos", "polycarbonate", "--rho-kg-m3", "1200,1e300", "--u-mj-kg", "0"]);
    assert_one_line_error(&inf, &["1e300", "polycarbonate", "inf"]);
    assert!(inf.stdout.is_empty(), "a partial table was printed");
}
