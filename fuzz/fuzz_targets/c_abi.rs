//! The C ABI's parsing entry points on arbitrary bytes, called as C calls
//! them: URDF text, config JSON, and a predictor name and options JSON for
//! `nop_compensator_new` (the first byte splits the input). Each gets a
//! status of its kind, never a panic (which the boundary would turn into
//! `NOP_STATUS_INTERNAL_ERROR`, refused here), and a failed constructor
//! leaves a zero handle.
#![no_main]

use std::ffi::CString;

use libfuzzer_sys::fuzz_target;
use nop::*;

fuzz_target!(|data: &[u8]| {
    unsafe {
        let mut robot = NopRobot::default();
        let s = nop_robot_from_urdf_text(data.as_ptr().cast(), data.len(), &mut robot);
        assert!(s == NopStatus::Ok || (s == NopStatus::UrdfError && robot == NopRobot::default()), "{s:?}");
        if s == NopStatus::Ok {
            assert_eq!(nop_robot_free(robot), NopStatus::Ok);
        }
        let mut config = NopConfig::default();
        let s = nop_config_from_json(data.as_ptr().cast(), data.len(), &mut config);
        assert!(s == NopStatus::Ok || (s == NopStatus::ConfigError && config == NopConfig::default()), "{s:?}");
        if s == NopStatus::Ok {
            assert_eq!(nop_config_free(config), NopStatus::Ok);
        }

        // A name and an options object, NUL-free, split at the first byte's position.
        let Some((&cut, rest)) = data.split_first() else { return };
        let clean: Vec<u8> = rest.iter().copied().filter(|&b| b != 0).collect();
        let at = usize::from(cut).min(clean.len());
        let (name, options) = (CString::new(&clean[..at]).unwrap(), CString::new(&clean[at..]).unwrap());
        let mut robot = NopRobot::default();
        let mut config = NopConfig::default();
        assert_eq!(nop_robot_xarm6(&mut robot), NopStatus::Ok);
        assert_eq!(nop_config_default(&mut config), NopStatus::Ok);
        let mut comp = NopCompensator::default();
        let s = nop_compensator_new(
            robot,
            config,
            name.as_ptr(),
            std::ptr::null(),
            std::ptr::null(),
            NOP_GUARD_DEFAULT,
            options.as_ptr(),
            &mut comp,
        );
        assert!(s != NopStatus::InternalError, "{s:?}");
        if s == NopStatus::Ok {
            assert_eq!(nop_compensator_free(comp), NopStatus::Ok);
        } else {
            assert_eq!(comp, NopCompensator::default());
        }
        assert_eq!(nop_config_free(config), NopStatus::Ok);
        assert_eq!(nop_robot_free(robot), NopStatus::Ok);
    }
});
