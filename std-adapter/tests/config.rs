//! The TOML config (issue 6 item 4): the default file round trip, every `Params` field in it,
//! errors placed at their key and line, the two camera forms, and the stage switches.

use froth::Error;
use froth::config::{CameraSpec, Config};
use froth_core::{Capacities, DensityRemoval, EmissionArea, Params, Stages};
use std::path::Path;
use std::process::Command;

fn parse(src: &str) -> froth::Result<Config> {
    Config::from_toml_str(src, Path::new("test.toml"))
}

/// The error's line, column, key and message; panics on success or another error.
fn config_error(src: &str) -> (Option<(usize, usize)>, Option<String>, String) {
    match parse(src) {
        Err(Error::Config { path, at, key, message }) => {
            assert_eq!(path, Path::new("test.toml"));
            (at, key, message)
        }
        other => panic!("expected a config error for {src:?}, got {other:?}"),
    }
}

/// The default file with its commented-out derived `[params]` defaults set explicitly.
fn with_derived_uncommented(src: &str) -> String {
    let derived = ["depth_jump", "world_reference_area", "particle_volume", "curvature_ref"];
    let derived = derived.iter().chain(&["surface_tolerance"]);
    let mut out = src.to_string();
    for name in derived {
        let commented = format!("\n# {name} = ");
        assert!(out.contains(&commented), "{name} is a commented-out derived default");
        out = out.replace(&commented, &format!("\n{name} = "));
    }
    out
}

#[test]
fn default_file_parses_back_to_the_default() {
    let text = Config::default_toml();
    assert_eq!(parse(&text).unwrap(), Config::default());
    // The derived defaults, written out, are the exact values for the default radius.
    assert_eq!(parse(&with_derived_uncommented(&text)).unwrap(), Config::default());
    // An empty file is the default too: every key is optional.
    assert_eq!(parse("").unwrap(), Config::default());
}

#[test]
fn every_params_field_is_in_the_default_file_with_a_comment() {
    // The field names as Debug prints them: "Params { particle_radius: 0.0125, ... }".
    let debug = format!("{:?}", Params::default());
    let body = debug.strip_prefix("Params { ").unwrap();
    let mut names = Vec::new();
    let mut depth = 0;
    let mut start = 0;
    for (i, c) in body.char_indices() {
        match c {
            '{' | '[' => depth += 1,
            '}' | ']' => depth -= 1,
            ':' if depth == 0 => {
                names.push(body[start..i].trim().trim_start_matches(", ").to_string())
            }
            ',' if depth == 0 => start = i,
            _ => {}
        }
    }
    // The Debug text was split at the top-level fields: first and last as declared.
    assert_eq!((names[0].as_str(), names.last().unwrap().as_str()), ("particle_radius", "seed"));
    let text = Config::default_toml();
    let params = text.split("\n[params]\n").nth(1).unwrap().split("\n[stages]\n").next().unwrap();
    let lines: Vec<&str> = params.lines().collect();
    for name in &names {
        let at = lines
            .iter()
            .position(|l| {
                l.starts_with(&format!("{name} = ")) || l.starts_with(&format!("# {name} = "))
            })
            .unwrap_or_else(|| panic!("`{name}` is not in [params] of the default file"));
        let comment = lines[at - 1];
        assert!(comment.starts_with("# ") && comment.contains("METHOD §"), "{name}: {comment}");
        assert!(comment.contains("unit: ") && comment.contains("default: "), "{name}: {comment}");
    }
    // And nothing else: every key line of [params] is a Params field.
    let keys: Vec<&str> = lines.iter().filter_map(|l| key_of(l)).collect();
    assert_eq!(keys.len(), names.len(), "{keys:?}");
    for key in keys {
        assert!(names.iter().any(|n| n == key), "`{key}` in [params] is not a Params field");
    }
    // Every key of every section has its comment line.
    let all: Vec<&str> = text.lines().collect();
    for (i, line) in all.iter().enumerate() {
        if key_of(line).is_some() && !line.starts_with("# ") {
            assert!(all[i - 1].starts_with("# "), "no comment above `{line}`");
        }
    }
}

/// The key of a `key = value` or `# key = value` line.
fn key_of(line: &str) -> Option<&str> {
    let key = line.strip_prefix("# ").unwrap_or(line).split_once(" = ")?.0;
    key.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_').then_some(key)
}

#[test]
fn left_out_params_follow_the_file_radius() {
    let c = parse("[params]\nparticle_radius = 0.5\n").unwrap();
    assert_eq!(c.params(), Params::for_radius(0.5));
    assert_eq!(
        (c.params.depth_jump, c.params.surface_tolerance, c.params.curvature_ref),
        (7.5, 1.0, 0.5)
    );
    let c = parse("[params]\nparticle_radius = 0.5\ndepth_jump = 0.25\nseed = 7\n").unwrap();
    assert_eq!(c.params, Params { depth_jump: 0.25, seed: 7, ..Params::for_radius(0.5) });
    let c = parse(
        "[params]\nemission_area = \"world\"\ndensity_removal = { keep_longest = { per_node = 3 } }\n\
         gravity = [0, 0, -9.8]\n",
    )
    .unwrap();
    assert_eq!(c.params.emission_area, EmissionArea::World);
    assert_eq!(c.params.density_removal, DensityRemoval::KeepLongest { per_node: 3 });
    assert_eq!(c.params.gravity, [0.0, 0.0, -9.8]);
    assert_eq!(
        parse("[params]\ndensity_removal = \"off\"\n").unwrap().params.density_removal,
        DensityRemoval::Off
    );
    assert_eq!(
        parse("[params]\ndensity_removal = \"random_new_first\"\n").unwrap().params.density_removal,
        DensityRemoval::RandomNewFirst
    );
    let c =
        parse("[capacities]\nfoam = 10\n[screen]\nwidth = 640\nheight = 360\n[run]\ndt = 0.02\n")
            .unwrap();
    assert_eq!(c.capacities(), Capacities { foam: 10, ..Config::default().capacities });
    assert_eq!((c.screen.width, c.screen.height, c.screen.spacing), (640, 360, 2.0));
    assert_eq!(c.run.dt, 0.02);
    assert_eq!(c.camera().unwrap().grid().nx, 321);
}

#[test]
fn unknown_keys_name_the_key_and_line() {
    let src =
        "# a comment\n[screen]\nwidth = 640\n\n[params]\nweber_weight = 3.0\nweber_wieght = 3.0\n";
    let (at, key, message) = config_error(src);
    assert_eq!(at, Some((7, 1)));
    assert_eq!(key.as_deref(), Some("params.weber_wieght"));
    assert!(
        message.contains("unknown key `weber_wieght`; did you mean `weber_weight`?"),
        "{message}"
    );

    let (at, key, message) = config_error("[stages]\ndensity = false\n  densty = true\n");
    assert_eq!((at, key.as_deref()), (Some((3, 3)), Some("stages.densty")));
    assert!(message.contains("did you mean `density`?"), "{message}");

    let (at, key, message) = config_error("seed = 1\n");
    assert_eq!((at, key.as_deref()), (Some((1, 1)), Some("seed")));
    assert!(message.contains("camera, screen, params, stages, capacities, run"), "{message}");

    let (at, key, _) = config_error("[camera.look_at]\neye = [0, 1, 5]\nfov = 40\n");
    assert_eq!((at, key.as_deref()), (Some((3, 1)), Some("camera.look_at.fov")));
    let (at, key, message) = config_error("[camera.fisheye]\n");
    assert_eq!((at, key.as_deref()), (Some((1, 9)), Some("camera.fisheye")));
    assert!(message.contains("look_at") && message.contains("matrices"), "{message}");
    let (_, key, message) = config_error("[camera]\n");
    assert_eq!(key.as_deref(), Some("camera"));
    assert!(message.contains("exactly one of [camera.look_at] and [camera.matrices]"), "{message}");
    let (at, _, message) = config_error("[params\n");
    assert_eq!(at.map(|a| a.0), Some(1));
    assert!(message.contains("expected `]`"), "{message}");
}

#[test]
fn wrong_types_name_the_key_and_line() {
    let (at, key, message) = config_error("[params]\nseed = 3\nweber_weight = \"lots\"\n");
    assert_eq!((at, key.as_deref()), (Some((3, 16)), Some("params.weber_weight")));
    assert!(message.contains("invalid type: string \"lots\", expected f32"), "{message}");
    let (at, key, _) = config_error("[stages]\ndensity = 1\n");
    assert_eq!((at.map(|a| a.0), key.as_deref()), (Some(2), Some("stages.density")));
    let (at, key, message) = config_error("[params]\ngravity = [0, -9.81]\n");
    assert_eq!((at.map(|a| a.0), key.as_deref()), (Some(2), Some("params.gravity")));
    assert!(message.contains("length 3"), "{message}");
    let (_, key, _) = config_error("[params]\nseed = -1\n");
    assert_eq!(key.as_deref(), Some("params.seed"));
    let (at, key, message) = config_error("[camera.matrices]\nview = [[1, 0, 0, 0]]\n");
    assert_eq!((at.map(|a| a.0), key.as_deref()), (Some(2), Some("camera.matrices.view")));
    assert!(message.contains("length"), "{message}");
    let (at, _, message) = config_error(
        "[camera.matrices]\nview = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n",
    );
    assert_eq!(at.map(|a| a.0), Some(1));
    assert!(message.contains("missing field `projection`"), "{message}");
}

#[test]
fn invalid_values_name_the_field_and_value() {
    let (at, key, message) = config_error("[params]\nweber_weight = 3.0\naccel_threshold = nan\n");
    assert_eq!((at, key.as_deref()), (Some((3, 1)), Some("params.accel_threshold")));
    assert!(message.starts_with("NaN is invalid: it must be finite and >= 0"), "{message}");
    let (at, key, message) = config_error("[params]\nparticle_radius = -0.5\n");
    assert_eq!((at, key.as_deref()), (Some((2, 1)), Some("params.particle_radius")));
    assert!(message.starts_with("-0.5 is invalid"), "{message}");
    // A component of a set array is placed at the array.
    let (at, key, _) = config_error("[params]\ngravity = [0, inf, 0]\n");
    assert_eq!((at, key.as_deref()), (Some((2, 1)), Some("params.gravity.y")));
    // A default that a set value makes invalid is named, and said not to be in the file.
    let (at, key, message) = config_error("[params]\nwave_speed_high = 0.5\n");
    assert_eq!((at, key.as_deref()), (Some((1, 2)), Some("params.wave_speed_low")));
    assert!(
        message.contains("at most wave_speed_high") && message.contains("not set in the file"),
        "{message}"
    );
    let (at, key, _) = config_error("\n[screen]\nwidth = 0\n");
    assert_eq!((at, key.as_deref()), (Some((3, 1)), Some("screen.width")));
    let (_, key, _) = config_error("[screen]\nspacing = 0.001\n");
    assert_eq!(key.as_deref(), Some("screen.spacing"));
    let (_, key, _) = config_error("[camera.look_at]\nnear = 30.0\n");
    assert_eq!(key.as_deref(), Some("camera.look_at.far"));
    let (at, key, _) = config_error("[camera.look_at]\neye = [0, 0.9, 5]\nup = [0, 0, -2]\n");
    assert_eq!((at.map(|a| a.0), key.as_deref()), (Some(3), Some("camera.look_at.up")));
    let (_, key, _) = config_error("[camera.look_at]\nfov_y_deg = 180\n");
    assert_eq!(key.as_deref(), Some("camera.look_at.fov_y_deg"));
    let zero = "[[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]";
    let (at, key, message) =
        config_error(&format!("[camera.matrices]\nview = {zero}\nprojection = {zero}\n"));
    assert_eq!((at.map(|a| a.0), key.as_deref()), (Some(1), Some("camera.matrices")));
    assert!(message.contains("not invertible"), "{message}");
    let (_, key, _) = config_error("[run]\ndt = 0\n");
    assert_eq!(key.as_deref(), Some("run.dt"));
    let (_, key, _) = config_error("[run]\ndomain_max = [1, 1, -5]\n");
    assert_eq!(key.as_deref(), Some("run.domain_max"));
    let (_, key, _) = config_error("[capacities]\nfoam = 99999999999\n");
    assert_eq!(key.as_deref(), Some("capacities.foam"));
    let (_, key, _) =
        config_error("[params]\ndensity_removal = { keep_longest = { per_node = 0 } }\n");
    assert_eq!(key.as_deref(), Some("params.density_removal.per_node"));
}

/// `[[a, b, c, d], ...]` of a glam matrix, row-major.
fn rows(m: glam::Mat4) -> String {
    let r = m.transpose().to_cols_array_2d();
    format!("{r:?}")
}

#[test]
fn matrices_form_builds_the_look_at_camera() {
    let look_at = Config::default();
    assert!(matches!(look_at.camera, CameraSpec::LookAt(_)));
    let camera = look_at.camera().unwrap();
    let src = format!(
        "[camera.matrices]\nview = {}\nprojection = {}\n",
        rows(camera.view()),
        rows(camera.projection())
    );
    let matrices = parse(&src).unwrap();
    assert!(matches!(matrices.camera, CameraSpec::Matrices(_)));
    assert_eq!(matrices.camera().unwrap(), camera);
    // Row-major means the translation is in the last column: the eye is at z = 5.
    let view = match matrices.camera {
        CameraSpec::Matrices(m) => m.view,
        CameraSpec::LookAt(_) => unreachable!(),
    };
    assert!(view[3] == [0.0, 0.0, 0.0, 1.0] && view[2][3] != 0.0, "{view:?}");

    // The commented-out block of the default file is the same camera.
    let text = Config::default_toml();
    let block: String = text
        .lines()
        .filter(|l| l.starts_with("# view = ") || l.starts_with("# projection = "))
        .map(|l| format!("{}\n", &l[2..]))
        .collect();
    let c = parse(&format!("[camera.matrices]\n{block}")).unwrap();
    assert_eq!(c.camera().unwrap(), camera);
}

#[test]
fn stage_switches_map_to_stage_bits() {
    for (name, bit) in Stages::NAMED {
        let c = parse(&format!("[stages]\n{name} = false\n")).unwrap();
        assert_eq!(c.stages(), Stages::ALL.without(bit), "{name}");
        assert_eq!(parse(&format!("[stages]\n{name} = true\n")).unwrap().stages(), Stages::ALL);
    }
    let all_off: String = Stages::NAMED.iter().map(|(n, _)| format!("{n} = false\n")).collect();
    assert_eq!(parse(&format!("[stages]\n{all_off}")).unwrap().stages(), Stages::NONE);
    let c = parse("[stages]\nsources = false\ndensity = false\n").unwrap();
    assert_eq!(c.stages(), Stages::ALL.without(Stages::SOURCES).without(Stages::DENSITY));
}

#[test]
fn load_names_the_file() {
    let dir = std::env::temp_dir().join(format!("froth-config-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, "[params]\n\nfade_in = -1.0\n").unwrap();
    let e = Config::load(&path).unwrap_err();
    let shown = e.to_string();
    assert_eq!(
        shown,
        format!(
            "{}:3:1: `params.fade_in`: -1 is invalid: it must be finite and >= 0",
            path.display()
        )
    );
    let missing = dir.join("missing.toml");
    assert!(matches!(Config::load(&missing), Err(Error::Io { path, .. }) if path == missing));
    std::fs::write(&path, Config::default_toml()).unwrap();
    assert_eq!(Config::load(&path).unwrap(), Config::default());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cli_prints_the_default_and_checks_files() {
    let froth = env!("CARGO_BIN_EXE_froth");
    let out = Command::new(froth).args(["config", "--print-default"]).output().unwrap();
    assert!(out.status.success());
    assert_eq!(String::from_utf8(out.stdout).unwrap(), Config::default_toml());

    let dir = std::env::temp_dir().join(format!("froth-config-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.toml");
    std::fs::write(&good, "[screen]\nwidth = 640\nheight = 360\n[stages]\ndensity = false\n")
        .unwrap();
    let out = Command::new(froth).args(["config", "--check"]).arg(&good).output().unwrap();
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(stdout.contains("640 × 360 px") && stdout.contains("321 × 181 nodes"), "{stdout}");
    assert!(stdout.contains("off: density"), "{stdout}");

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[screen]\nwidht = 640\n").unwrap();
    let out = Command::new(froth).args(["config", "--check"]).arg(&bad).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("bad.toml:2:1: `screen.widht`: unknown key"), "{stderr}");
    // One of the two actions is required.
    assert!(!Command::new(froth).arg("config").output().unwrap().status.success());
    std::fs::remove_dir_all(&dir).unwrap();
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
    /// Edits of the default file (cut, duplicated or replaced by TOML-ish tokens) give a config
    /// or an error, never a panic; an error with a place names a line inside the file.
    #[test]
    fn edited_files_are_configs_or_errors(
        edits in proptest::collection::vec(
            (0.0f64..1.0, 0usize..40, proptest::sample::select(vec![
                "", "=", "[", "]", "\n", "\"", "nan", "-1", "1e39", "0", "{", "}", ",", "x = 1\n",
                "[camera.matrices]\n", "[params]\n", "true", "#", "'", "0x", "ε",
            ])),
            1..6,
        )
    ) {
        let mut text = Config::default_toml();
        for (at, cut, token) in edits {
            let mut i = (at * text.len() as f64) as usize;
            while !text.is_char_boundary(i) {
                i -= 1;
            }
            let mut j = (i + cut).min(text.len());
            while !text.is_char_boundary(j) {
                j -= 1;
            }
            text.replace_range(i..j, token);
        }
        match parse(&text) {
            Ok(c) => { c.camera().unwrap(); }
            Err(Error::Config { at: Some((line, column)), .. }) => {
                proptest::prop_assert!(line >= 1 && line <= text.lines().count() + 1 && column >= 1);
            }
            Err(Error::Config { at: None, .. }) => {}
            Err(e) => proptest::prop_assert!(false, "not a config error: {e}"),
        }
    }
}
