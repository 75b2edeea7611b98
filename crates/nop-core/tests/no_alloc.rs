//! The hot paths allocate nothing on a warmed `Data`: a counting global
//! allocator proves it. (One test in this binary so no other test allocates
//! concurrently.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn dynamics_allocate_nothing_on_a_warm_data() {
    let model = nop_core::robots::xarm6();
    let mut data = nop_core::Data::new(&model);
    let (q, v, a) = ([0.1, -0.4, 0.3, 0.8, -0.2, 0.5], [0.5, 0.1, -0.3, 0.2, 0.9, -1.0], [1.0, 2.0, -1.0, 0.5, 0.0, 3.0]);
    // Warm up, then count.
    nop_core::rnea(&model, &mut data, &q, &v, &a).unwrap();
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut checksum = 0.0;
    for _ in 0..100 {
        checksum += nop_core::rnea(&model, &mut data, &q, &v, &a).unwrap()[0];
        checksum += nop_core::aba(&model, &mut data, &q, &v, &a).unwrap()[0];
        checksum += nop_core::crba(&model, &mut data, &q).unwrap()[0];
        checksum += nop_core::nonlinear_effects(&model, &mut data, &q, &v).unwrap()[0];
        checksum += nop_core::gravity(&model, &mut data, &q).unwrap()[0];
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(checksum.is_finite());
    assert_eq!(after - before, 0, "the dynamics allocated {} times in 500 calls", after - before);
    // The counter works: an allocation is seen.
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(ALLOCATIONS.load(Ordering::SeqCst) > after, "{}", v.len());
}
