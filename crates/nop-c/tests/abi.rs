//! The C ABI's contract, called as C calls it: a NULL pointer, a wrong length,
//! a zero, freed or other kind's handle, bad text and bad JSON each get their
//! status and a message naming the problem, and nothing crashes; the
//! commands are the core compensator's bit for bit.

use std::ffi::{c_char, CStr};
use std::ptr::{null, null_mut};

use nop::*;
use nop_core::sim::{Compensator, CompensatorOptions, NumericalPredictor, Reference, SimConfig};
use proptest::prelude::*;

fn message() -> String {
    unsafe { CStr::from_ptr(nop_last_error_message()) }.to_string_lossy().into_owned()
}

fn xarm6() -> NopRobot {
    let mut robot = NopRobot::default();
    assert_eq!(unsafe { nop_robot_xarm6(&mut robot) }, NopStatus::Ok);
    robot
}

fn config(json: &str) -> NopConfig {
    let mut config = NopConfig::default();
    assert_eq!(unsafe { nop_config_from_json(json.as_ptr().cast(), json.len(), &mut config) }, NopStatus::Ok, "{}", message());
    config
}

fn compensator(robot: NopRobot, config: NopConfig, predictor: &CStr) -> (NopStatus, NopCompensator) {
    let mut comp = NopCompensator { id: 12345 };
    let status = unsafe { nop_compensator_new(robot, config, predictor.as_ptr(), null(), null(), NOP_GUARD_DEFAULT, null(), &mut comp) };
    (status, comp)
}

#[test]
fn null_pointers_wrong_lengths_and_bad_handles_are_status_codes() {
    let robot = xarm6();
    let config = config("{}");
    let (status, comp) = compensator(robot, config, c"numerical");
    assert_eq!(status, NopStatus::Ok);
    let x = [0.0; 12];
    let mut u = [0.0; 6];
    unsafe {
        assert_eq!(nop_compensator_measure(comp, 0.0, null(), 12, null_mut()), NopStatus::NullPointer);
        assert!(message().contains("nop_compensator_measure: null pointer: x"), "{}", message());
        assert_eq!(nop_last_error_status(), NopStatus::NullPointer);
        assert_eq!(nop_compensator_measure(comp, 0.0, x.as_ptr(), 11, null_mut()), NopStatus::ShapeError);
        assert!(message().contains("x has length 11, expected 12"), "{}", message());
        // A misaligned array is refused, not read.
        let bytes = [0u8; 8 * 13];
        let misaligned = bytes.as_ptr().wrapping_add(usize::from((bytes.as_ptr() as usize).is_multiple_of(2))).cast::<f64>();
        assert_eq!(nop_compensator_measure(comp, 0.0, misaligned, 12, null_mut()), NopStatus::InputError);
        assert!(message().contains("aligned"), "{}", message());
        // A success leaves the last error as it was.
        let mut used = false;
        assert_eq!(nop_compensator_measure(comp, 0.0, x.as_ptr(), 12, &mut used), NopStatus::Ok);
        assert!(used);
        assert!(message().contains("aligned"));
        assert_eq!(nop_compensator_command(comp, 0.0, u.as_mut_ptr(), 7), NopStatus::ShapeError);
        assert!(message().contains("u has length 7, expected 6"), "{}", message());
        assert_eq!(nop_compensator_command(comp, 0.0, null_mut(), 6), NopStatus::NullPointer);
        // The failed calls changed nothing: the tick's command is still to come.
        assert_eq!(nop_compensator_command(comp, 0.0, u.as_mut_ptr(), 6), NopStatus::Ok);
        // Two commands in one tick: the core's input error, unchanged state.
        assert_eq!(nop_compensator_command(comp, 0.0, u.as_mut_ptr(), 6), NopStatus::InputError);
        assert_eq!(nop_compensator_measure(comp, f64::NAN, x.as_ptr(), 12, null_mut()), NopStatus::InputError);
        let mut stats = NopStats::default();
        assert_eq!(nop_compensator_stats(comp, null_mut()), NopStatus::NullPointer);
        assert_eq!(nop_compensator_stats(comp, &mut stats), NopStatus::Ok);
        assert_eq!((stats.measurements, stats.commands), (1, 1));

        // Freed: every call is an invalid handle, a second free too; the zero handle and another kind's as well.
        assert_eq!(nop_compensator_free(comp), NopStatus::Ok);
        assert_eq!(nop_compensator_command(comp, 0.001, u.as_mut_ptr(), 6), NopStatus::InvalidHandle);
        assert!(message().contains("was freed"), "{}", message());
        assert_eq!(nop_compensator_measure(comp, 0.001, x.as_ptr(), 12, null_mut()), NopStatus::InvalidHandle);
        assert_eq!(nop_compensator_free(comp), NopStatus::InvalidHandle);
        assert_eq!(nop_compensator_free(NopCompensator::default()), NopStatus::InvalidHandle);
        assert!(message().contains("zero compensator handle"), "{}", message());
        assert_eq!(nop_compensator_command(NopCompensator { id: robot.id }, 0.0, u.as_mut_ptr(), 6), NopStatus::InvalidHandle);
        assert!(message().contains("is not a compensator handle"), "{}", message());
        // A new compensator reuses the slot with a new generation: the old handle stays refused.
        let (status, again) = compensator(robot, config, c"numerical");
        assert_eq!(status, NopStatus::Ok);
        assert_ne!(again, comp);
        assert_eq!(nop_compensator_command(comp, 0.0, u.as_mut_ptr(), 6), NopStatus::InvalidHandle);
        assert_eq!(nop_compensator_free(again), NopStatus::Ok);

        // The robot and the config may go first: a compensator keeps what it needs.
        let (status, kept) = compensator(robot, config, c"picard");
        assert_eq!(status, NopStatus::Ok);
        assert_eq!(nop_robot_free(robot), NopStatus::Ok);
        assert_eq!(nop_config_free(config), NopStatus::Ok);
        assert_eq!(nop_robot_free(robot), NopStatus::InvalidHandle);
        assert_eq!(nop_config_free(config), NopStatus::InvalidHandle);
        assert_eq!(nop_compensator_measure(kept, 0.0, x.as_ptr(), 12, null_mut()), NopStatus::Ok);
        assert_eq!(nop_compensator_command(kept, 0.0, u.as_mut_ptr(), 6), NopStatus::Ok);
        assert_eq!(nop_compensator_free(kept), NopStatus::Ok);
        let (status, none) = compensator(robot, config, c"numerical");
        assert_eq!((status, none), (NopStatus::InvalidHandle, NopCompensator::default()), "a failed constructor zeroes *out");
        let mut robot2 = NopRobot { id: 7 };
        assert_eq!(nop_robot_xarm6(null_mut()), NopStatus::NullPointer);
        assert_eq!(nop_robot_from_urdf_path(null(), &mut robot2), NopStatus::NullPointer);
        assert_eq!(robot2, NopRobot::default());
    }
}

#[test]
fn bad_documents_names_and_options_name_the_problem() {
    let robot = xarm6();
    let mut out_robot = NopRobot::default();
    let mut out_config = NopConfig::default();
    unsafe {
        let urdf = "<robot name='r'><link name='a'/><joint name='j' type='revolute'><parent link='a'/><child link='zz'/></joint></robot>";
        assert_eq!(nop_robot_from_urdf_text(urdf.as_ptr().cast(), urdf.len(), &mut out_robot), NopStatus::UrdfError);
        assert!(message().starts_with("nop_robot_from_urdf_text: URDF error in <string>"), "{}", message());
        let bytes = [0xffu8, 0xfe, b'<'];
        assert_eq!(nop_robot_from_urdf_text(bytes.as_ptr().cast(), 3, &mut out_robot), NopStatus::UrdfError);
        assert!(message().contains("not UTF-8"), "{}", message());
        // The text's length is the caller's: only `len` bytes are read (here a prefix of a valid URDF).
        let text = nop_core::robot::bundled::XARM6_URDF;
        assert_eq!(nop_robot_from_urdf_text(text.as_ptr().cast(), text.len() / 2, &mut out_robot), NopStatus::UrdfError);
        assert_eq!(nop_robot_from_urdf_text(text.as_ptr().cast(), text.len(), &mut out_robot), NopStatus::Ok);
        let mut nv = 0usize;
        assert_eq!(nop_robot_nv(out_robot, &mut nv), NopStatus::Ok);
        assert_eq!(nv, 6);
        assert_eq!(nop_robot_free(out_robot), NopStatus::Ok);
        assert_eq!(nop_robot_from_urdf_path(c"/no/such/robot.urdf".as_ptr(), &mut out_robot), NopStatus::UrdfError);
        assert!(message().contains("/no/such/robot.urdf"), "{}", message());

        for (json, field) in [(r#"{"dt": "fast"}"#, "dt"), (r#"{"dtt": 0.001}"#, "dtt"), ("[1, 2]", "config"), ("{", "config")] {
            assert_eq!(nop_config_from_json(json.as_ptr().cast(), json.len(), &mut out_config), NopStatus::ConfigError, "{json}");
            assert!(message().contains(&format!("config error: {field}")), "{json}: {}", message());
        }
        let bad = config(r#"{"dt": -1.0}"#);
        let (status, _) = compensator(robot, bad, c"numerical");
        assert_eq!(status, NopStatus::ConfigError);
        assert!(message().contains("dt"), "{}", message());
        let good = config("{}");
        let (status, _) = compensator(robot, good, c"rk5");
        assert_eq!(status, NopStatus::ConfigError);
        assert!(message().contains("predictor = \"rk5\"") && message().contains("\"case1+guard\""), "{}", message());
        // A neural predictor without a model or a bundled folder names `model`.
        let (status, _) = compensator(robot, good, c"case2");
        assert_eq!(status, NopStatus::ConfigError);
        assert!(message().contains("config error: model"), "{}", message());
        let mut comp = NopCompensator::default();
        let status = nop_compensator_new(robot, good, c"numerical".as_ptr(), null(), null(), 1, null(), &mut comp);
        assert_eq!(status, NopStatus::ConfigError);
        assert!(message().contains("config error: guard"), "{}", message());
        let status = nop_compensator_new(robot, good, null(), null(), null(), 7, null(), &mut comp);
        assert!(status == NopStatus::ConfigError && message().contains("NOP_GUARD_OFF"), "{}", message());
        let status = nop_compensator_new(robot, good, null(), null(), null(), -1, c"{\"max_age\": 1}".as_ptr(), &mut comp);
        assert!(status == NopStatus::ConfigError && message().contains("max_age"), "{}", message());
        let latin1 = [b'n', 0xe9, 0];
        let status = nop_compensator_new(robot, good, latin1.as_ptr().cast::<c_char>(), null(), null(), -1, null(), &mut comp);
        assert!(status == NopStatus::ConfigError && message().contains("predictor"), "{}", message());
        let mut x = [0.0; 12];
        let tau = [0.0; 6];
        assert_eq!(nop_robot_rk4_step(robot, x.as_mut_ptr(), 12, tau.as_ptr(), 6, 0.0), NopStatus::ConfigError);
        x[3] = f64::INFINITY;
        assert_eq!(nop_robot_rk4_step(robot, x.as_mut_ptr(), 12, tau.as_ptr(), 6, 1e-3), NopStatus::InputError);
        assert_eq!(x[3], f64::INFINITY, "x is left as it was");
        assert_eq!(nop_config_free(good), NopStatus::Ok);
        assert_eq!(nop_config_free(bad), NopStatus::Ok);
        assert_eq!(nop_robot_free(robot), NopStatus::Ok);
    }
    assert_eq!(unsafe { CStr::from_ptr(nop_status_name(2)) }, c"NOP_STATUS_SHAPE_ERROR");
    assert_eq!(unsafe { CStr::from_ptr(nop_status_name(99)) }, c"NOP_STATUS_UNKNOWN");
    assert_eq!(unsafe { CStr::from_ptr(nop_version()) }.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
}

#[test]
fn the_last_error_is_per_thread() {
    nop_robot_free(NopRobot::default());
    assert_eq!(nop_last_error_status(), NopStatus::InvalidHandle);
    std::thread::spawn(|| {
        assert_eq!(nop_last_error_status(), NopStatus::Ok);
        assert_eq!(message(), "");
        let mut c = NopConfig::default();
        assert_eq!(unsafe { nop_config_from_json(null(), 0, &mut c) }, NopStatus::NullPointer);
    })
    .join()
    .unwrap();
    assert_eq!(nop_last_error_status(), NopStatus::InvalidHandle);
}

#[test]
fn compensators_on_their_own_threads_give_the_core_compensators_commands_bit_for_bit() {
    let robot = xarm6();
    let json = r#"{"predictor_step": 0.02, "delay": 0.1}"#;
    let cfg = config(json);
    let core_config = <SimConfig as nop_core::Params>::from_json(json).unwrap();
    let model = nop_core::robot::bundled::xarm6();
    let threads: Vec<_> = (0..3)
        .map(|seed| {
            let (status, comp) = compensator(robot, cfg, c"numerical");
            assert_eq!(status, NopStatus::Ok);
            let (model, core_config) = (model.clone(), core_config.clone());
            std::thread::spawn(move || {
                let reference = Reference::from_config(&core_config, &model);
                let predictor = NumericalPredictor::from_config(&core_config);
                let mut ours = Compensator::new(&model, &core_config, Some(reference), predictor, &CompensatorOptions::default()).unwrap();
                let (mut x, mut u) = (vec![0.0; 12], vec![0.0; 6]);
                x[0] = 0.1 * seed as f64;
                for k in 0..600 {
                    let t = k as f64 * 1e-3;
                    if k % 50 == 0 {
                        assert_eq!(unsafe { nop_compensator_measure(comp, t, x.as_ptr(), 12, null_mut()) }, NopStatus::Ok);
                        ours.measure(t, &x).unwrap();
                    }
                    assert_eq!(unsafe { nop_compensator_command(comp, t, u.as_mut_ptr(), 6) }, NopStatus::Ok);
                    let expected = ours.command(t).unwrap();
                    assert_eq!(u.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), expected.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
                    assert_eq!(unsafe { nop_robot_rk4_step(robot, x.as_mut_ptr(), 12, u.as_ptr(), 6, 1e-3) }, NopStatus::Ok);
                }
                assert_eq!(nop_compensator_free(comp), NopStatus::Ok);
            })
        })
        .collect();
    for t in threads {
        t.join().unwrap();
    }
}

#[test]
fn an_estimated_delay_gives_the_core_compensators_commands_and_estimate_bit_for_bit() {
    let robot = xarm6();
    let json = r#"{"noise_std_q": 0, "noise_std_v": 0}"#;
    let cfg = config(json);
    let core_config = <SimConfig as nop_core::Params>::from_json(json).unwrap();
    let model = nop_core::robot::bundled::xarm6();
    let options_json = r#"{"min_delay": 0.1, "max_delay": 0.3, "per_input": true}"#;
    let (status, comp) = compensator(robot, cfg, c"numerical");
    assert_eq!(status, NopStatus::Ok);
    let (mut groups, mut estimate, mut se, mut determined) = (0usize, [0.0; 6], [0.0; 6], [false; 6]);
    // Before estimation is asked for: an input error naming it.
    assert_eq!(unsafe { nop_compensator_delay_groups(comp, &mut groups) }, NopStatus::InputError);
    assert!(message().contains("nop_compensator_estimate_delay first"), "{}", message());
    let bad = [
        (c"{\"min_delay\": 0.3, \"max_delay\": 0.1}", "lo ≤ hi"),
        (c"{\"min_delay\": -0.1}", "delay_range = -0.1"),
        (c"{\"max_delay\": 2000.0}", "at most 1000000 steps"),
        (c"{\"bogus\": 1}", "bogus"),
    ];
    for (text, field) in bad {
        assert_eq!(unsafe { nop_compensator_estimate_delay(comp, text.as_ptr()) }, NopStatus::ConfigError, "{text:?}");
        assert!(message().contains(field), "{text:?}: {}", message());
    }
    let options = std::ffi::CString::new(options_json).unwrap();
    assert_eq!(unsafe { nop_compensator_estimate_delay(comp, options.as_ptr()) }, NopStatus::Ok, "{}", message());
    assert_eq!(unsafe { nop_compensator_delay_groups(comp, &mut groups) }, NopStatus::Ok);
    assert_eq!(groups, 6);
    let reference = Reference::from_config(&core_config, &model);
    let mut ours =
        Compensator::new(&model, &core_config, Some(reference), NumericalPredictor::exact(), &CompensatorOptions::default()).unwrap();
    ours.estimate_delay(&<nop_core::sim::DelayEstimateOptions as nop_core::Params>::from_json(options_json).unwrap()).unwrap();
    // The plant's inputs arrive 0.22 s late (a FIFO); measurements every 20 ms.
    let (mut x, mut u, late) = (vec![0.0; 12], vec![0.0; 6], 220);
    let mut fifo = std::collections::VecDeque::from(vec![vec![0.0; 6]; late]);
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        if k % 20 == 0 {
            assert_eq!(unsafe { nop_compensator_measure(comp, t, x.as_ptr(), 12, null_mut()) }, NopStatus::Ok);
            ours.measure(t, &x).unwrap();
        }
        assert_eq!(unsafe { nop_compensator_command(comp, t, u.as_mut_ptr(), 6) }, NopStatus::Ok);
        let expected = ours.command(t).unwrap();
        assert_eq!(u.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), expected.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), "tick {k}");
        fifo.push_back(u.to_vec());
        let applied = fifo.pop_front().unwrap();
        assert_eq!(unsafe { nop_robot_rk4_step(robot, x.as_mut_ptr(), 12, applied.as_ptr(), 6, 1e-3) }, NopStatus::Ok);
    }
    let status = unsafe { nop_compensator_delay_estimate(comp, estimate.as_mut_ptr(), se.as_mut_ptr(), determined.as_mut_ptr(), 6) };
    assert_eq!(status, NopStatus::Ok);
    let e = ours.delay_estimator().unwrap();
    assert_eq!(estimate.to_vec(), e.estimate_seconds().collect::<Vec<_>>());
    assert_eq!(se.to_vec(), e.standard_error_seconds().collect::<Vec<_>>());
    assert_eq!(determined.to_vec(), e.determined().collect::<Vec<_>>());
    // The estimate moved from the first guess (0.2 s) to the plant's 0.22 s.
    assert!(estimate.iter().all(|d| (d - 0.22).abs() < 0.01), "{estimate:?}");
    // Too short an array, NULL optional arrays, and after the loop started: codes.
    assert_eq!(unsafe { nop_compensator_delay_estimate(comp, estimate.as_mut_ptr(), null_mut(), null_mut(), 1) }, NopStatus::ShapeError);
    assert_eq!(unsafe { nop_compensator_delay_estimate(comp, estimate.as_mut_ptr(), null_mut(), null_mut(), 6) }, NopStatus::Ok);
    assert_eq!(unsafe { nop_compensator_estimate_delay(comp, null()) }, NopStatus::InputError);
    assert_eq!(nop_compensator_free(comp), NopStatus::Ok);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// The parsing entry points on arbitrary bytes: a status, never a panic
    /// (the boundary's guard would turn one into NOP_STATUS_INTERNAL_ERROR, which fails here).
    #[test]
    fn the_parsing_entry_points_take_any_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let mut robot = NopRobot::default();
        let mut config = NopConfig::default();
        unsafe {
            let s = nop_robot_from_urdf_text(bytes.as_ptr().cast(), bytes.len(), &mut robot);
            prop_assert!(s == NopStatus::Ok || s == NopStatus::UrdfError, "{s:?}: {}", message());
            let s = nop_config_from_json(bytes.as_ptr().cast(), bytes.len(), &mut config);
            prop_assert!(s == NopStatus::Ok || s == NopStatus::ConfigError, "{s:?}: {}", message());
            if s == NopStatus::Ok {
                nop_config_free(config);
            }
        }
    }
}
