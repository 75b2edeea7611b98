//! A tick through the C ABI (`nop_compensator_measure` + `nop_compensator_command`,
//! the handle lookups and the status guard included) allocates nothing: a
//! counting global allocator proves it, as nop-core's `tests/no_alloc.rs` does
//! for the core. (One test in this binary, counting only its own thread.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use nop::*;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

std::thread_local! {
    static COUNTED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTED.with(|c| c.get()) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_tick_through_the_c_abi_allocates_nothing() {
    COUNTED.with(|c| c.set(true));
    let (mut robot, mut config, mut comp) = (NopRobot::default(), NopConfig::default(), NopCompensator::default());
    unsafe {
        assert_eq!(nop_robot_xarm6(&mut robot), NopStatus::Ok);
        let json = r#"{"predictor_step": 0.02}"#;
        assert_eq!(nop_config_from_json(json.as_ptr().cast(), json.len(), &mut config), NopStatus::Ok);
        // The numerical predictor (the default; "none" lets this delayed loop diverge) and Picard's.
        // And the numerical predictor estimating one delay per input (read back at each measurement).
        let per_input = c"{\"min_delay\": 0.1, \"max_delay\": 0.3, \"per_input\": true}";
        for (predictor, estimate) in [(c"numerical", None), (c"picard", None), (c"numerical", Some(per_input))] {
            let status = nop_compensator_new(
                robot,
                config,
                predictor.as_ptr(),
                std::ptr::null(),
                std::ptr::null(),
                NOP_GUARD_DEFAULT,
                std::ptr::null(),
                &mut comp,
            );
            assert_eq!(status, NopStatus::Ok, "{predictor:?}");
            if let Some(options) = estimate {
                assert_eq!(nop_compensator_estimate_delay(comp, options.as_ptr()), NopStatus::Ok);
            }
            let mut delays = [0.0; 6];
            let n = 6;
            let mut x = vec![0.0; 2 * n];
            let mut u = vec![0.0; n];
            let mut used = false;
            // The plant receives each command D = 0.2 s (200 ticks) later; before that, the holding input.
            let mut hold = vec![0.0; n];
            assert_eq!(nop_compensator_holding_input(comp, x.as_ptr(), x.len(), hold.as_mut_ptr(), n), NopStatus::Ok);
            let mut fifo: std::collections::VecDeque<Vec<f64>> = (0..200).map(|_| hold.clone()).collect();
            // Warm: the first measurement fills the delay line, a late one sizes the replay's buffers.
            for k in 0..300 {
                let t = k as f64 * 1e-3;
                if k % 50 == 0 {
                    let late = if k % 100 == 0 && k > 0 { t - 0.01 } else { t };
                    assert_eq!(nop_compensator_measure(comp, late, x.as_ptr(), x.len(), &mut used), NopStatus::Ok);
                }
                assert_eq!(nop_compensator_command(comp, t, u.as_mut_ptr(), u.len()), NopStatus::Ok);
                fifo.push_back(u.clone());
                let arrived = fifo.pop_front().unwrap();
                assert_eq!(
                    nop_robot_rk4_step(robot, x.as_mut_ptr(), x.len(), arrived.as_ptr(), n, 1e-3),
                    NopStatus::Ok,
                    "{predictor:?} at {k}"
                );
            }
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            let mut ticks = 0;
            for k in 300..2300 {
                let t = k as f64 * 1e-3;
                if k % 50 == 0 {
                    // A late measurement too (replayed from the history): still no allocation.
                    let late = if k % 100 == 0 { t - 0.01 } else { t };
                    assert_eq!(nop_compensator_measure(comp, late, x.as_ptr(), x.len(), &mut used), NopStatus::Ok);
                    assert!(used);
                    if estimate.is_some() {
                        let status =
                            nop_compensator_delay_estimate(comp, delays.as_mut_ptr(), std::ptr::null_mut(), std::ptr::null_mut(), 6);
                        assert_eq!(status, NopStatus::Ok);
                    }
                }
                assert_eq!(nop_compensator_command(comp, t, u.as_mut_ptr(), u.len()), NopStatus::Ok);
                ticks += 1;
                // The plant's step is not the tick's (rk4_step makes its workspace): not counted.
                COUNTED.with(|c| c.set(false));
                fifo.push_back(u.clone());
                let arrived = fifo.pop_front().unwrap();
                assert_eq!(nop_robot_rk4_step(robot, x.as_mut_ptr(), x.len(), arrived.as_ptr(), n, 1e-3), NopStatus::Ok);
                COUNTED.with(|c| c.set(true));
            }
            let after = ALLOCATIONS.load(Ordering::SeqCst);
            assert!(u.iter().all(|v| v.is_finite()));
            assert_eq!(
                after - before,
                0,
                "{predictor:?}, {estimate:?}: {ticks} ticks through the C ABI allocated {} times",
                after - before
            );
            assert!(estimate.is_none() || delays.iter().all(|d| (0.1..=0.3).contains(d)), "{delays:?}");
            // The counter counts: a failed call allocates its message.
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            assert_eq!(nop_compensator_command(comp, 0.0, u.as_mut_ptr(), u.len()), NopStatus::InputError);
            assert!(ALLOCATIONS.load(Ordering::SeqCst) > before, "the error path's message was not counted");
            let mut stats = NopStats::default();
            assert_eq!(nop_compensator_stats(comp, &mut stats), NopStatus::Ok);
            assert_eq!(stats.commands, 2300);
            assert_eq!(stats.late_measurements, 22);
            assert_eq!(nop_compensator_free(comp), NopStatus::Ok);
        }
        assert_eq!(nop_config_free(config), NopStatus::Ok);
        assert_eq!(nop_robot_free(robot), NopStatus::Ok);
    }
}
