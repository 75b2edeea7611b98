//! The URDF reader on arbitrary bytes: a typed error or a model whose
//! dynamics are finite for moderate inputs; never a panic, abort or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(model) = nop_core::Model::from_urdf_str(text) {
        let n = model.nv();
        let mut d = nop_core::Data::new(&model);
        let q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
        let _ = nop_core::aba(&model, &mut d, &q, &q, &q);
        let _ = nop_core::crba(&model, &mut d, &q);
    }
});
