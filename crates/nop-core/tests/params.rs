//! The parameter structs' one reader and writer: JSON, TOML, YAML, errors that name the field.

use nop_core::rollouts::RolloutOptions;
use nop_core::sim::{Sampling, SimConfig};
use nop_core::{NopError, Params};

fn field_of(e: NopError) -> String {
    match e {
        NopError::Config { field, .. } => field,
        other => panic!("expected a config error, got {other}"),
    }
}

fn changed() -> SimConfig {
    SimConfig {
        delay: 0.1,
        reference_phases: vec![0.0, 0.5, 1.0, 1.5, 2.0, 2.5],
        plant_substeps: 3,
        use_urdf_effort_limits: true,
        ..SimConfig::default()
    }
}

#[test]
fn the_field_table_lists_every_serialised_field_in_order() {
    let keys: Vec<String> = SimConfig::default().to_map().keys().cloned().collect();
    let mut names: Vec<String> = SimConfig::FIELDS.iter().map(|f| f.name.to_string()).collect();
    let mut sorted_keys = keys.clone();
    sorted_keys.sort();
    names.sort();
    assert_eq!(sorted_keys, names);
    assert!(SimConfig::FIELDS.iter().all(|f| !f.doc.trim().is_empty() && !f.unit.is_empty()));
    let options: Vec<&str> = RolloutOptions::FIELDS.iter().map(|f| f.name).collect();
    assert_eq!(options.len(), RolloutOptions::default().to_map().len());
}

#[test]
fn json_toml_and_yaml_round_trip() {
    let c = changed();
    assert_eq!(SimConfig::from_json(&c.to_json()).unwrap(), c);
    let toml = c.to_toml();
    assert!(toml.contains("delay = 0.1  # s: Input delay D"), "{toml}");
    assert_eq!(SimConfig::from_toml(&toml, "t.toml").unwrap(), c);
    assert_eq!(SimConfig::from_yaml(&c.to_yaml(), "t.yaml").unwrap(), c);
    let o = RolloutOptions {
        sampling: Sampling::Bounded { h_min: 0.02, h_max: 0.1 },
        amplitude_range: [0.1, 0.5],
        ..RolloutOptions::default()
    };
    assert_eq!(RolloutOptions::from_toml(&o.to_toml(), "o.toml").unwrap(), o);
    assert_eq!(RolloutOptions::from_yaml(&o.to_yaml(), "o.yaml").unwrap(), o);
}

#[test]
fn files_are_written_atomically_and_read_back_by_extension() {
    let dir = std::env::temp_dir().join(format!("nop-params-{}", std::process::id()));
    for name in ["c.toml", "c.yaml", "sub/c.yml"] {
        let path = dir.join(name);
        changed().save(&path).unwrap();
        assert_eq!(SimConfig::load(&path).unwrap(), changed());
    }
    let leftovers: Vec<_> =
        std::fs::read_dir(&dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().ends_with(".tmp")).collect();
    assert!(leftovers.is_empty());
    assert!(matches!(SimConfig::load(&dir.join("missing.toml")), Err(NopError::Io { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn errors_name_the_field() {
    assert_eq!(field_of(SimConfig::from_toml("dtt = 1.0", "x").unwrap_err()), "dtt");
    assert_eq!(field_of(SimConfig::from_toml("dt = \"fast\"", "x").unwrap_err()), "dt");
    assert_eq!(field_of(SimConfig::from_toml("dt = nan", "x").unwrap_err()), "dt");
    assert_eq!(field_of(SimConfig::from_yaml("delay: .inf", "x").unwrap_err()), "delay");
    assert_eq!(field_of(SimConfig::from_json(r#"{"plant_substeps": 1.5}"#).unwrap_err()), "plant_substeps");
    assert_eq!(field_of(SimConfig::from_json(r#"{"use_urdf_effort_limits": 1}"#).unwrap_err()), "use_urdf_effort_limits");
    assert_eq!(field_of(SimConfig::from_json(r#"{"reference_phases": [1, "a"]}"#).unwrap_err()), "reference_phases");
    assert_eq!(field_of(RolloutOptions::from_json(r#"{"sampling": {"kind": "sometimes"}}"#).unwrap_err()), "sampling");
    assert_eq!(field_of(SimConfig::from_toml("dt = [", "bad.toml").unwrap_err()), "config");
    // Integers are numbers: `duration = 2` is 2.0 s.
    assert_eq!(SimConfig::from_toml("duration = 2", "x").unwrap().duration, 2.0);
}

#[test]
fn describe_lists_every_field_with_its_default() {
    let text = SimConfig::describe();
    for f in SimConfig::FIELDS {
        assert!(text.contains(f.name), "{} missing from\n{text}", f.name);
    }
    assert!(text.lines().any(|l| l.starts_with("dt ") && l.contains("0.001") && l.contains("[s]")), "{text}");
}
