//! The wire layout: printed for other languages, free of implicit padding, and the type names
//! iceoryx2 announces are the documented ones.

use iceoryx2::prelude::ZeroCopySend;
use latticedb_ipc_types::*;

#[test]
fn every_type_is_packed_without_implicit_padding() {
    for l in layouts() {
        println!("{} size {} align {}", l.type_name, l.size, l.align);
        let mut end = 0;
        for f in &l.fields {
            println!("  {:<32} offset {:>4} size {:>4}", f.name, f.offset, f.size);
            assert_eq!(f.offset, end, "{}: padding before {}", l.type_name, f.name);
            end = f.offset + f.size;
        }
        assert_eq!(end, l.size, "{}: trailing padding", l.type_name);
        assert_eq!(l.size % l.align, 0);
    }
}

#[test]
fn type_names_are_explicit_and_versioned() {
    // SAFETY: type_name only reads the derive's constant.
    let names = unsafe {
        [
            ResponseHeader::type_name(),
            InfoRequest::type_name(),
            InfoResponse::type_name(),
            Criterion::type_name(),
            PredictRequest::type_name(),
            PredictResponse::type_name(),
            ProbabilityRequest::type_name(),
            BatchRequest::type_name(),
            EmpiricalRequest::type_name(),
            ProbabilityResponse::type_name(),
        ]
    };
    let layouts = layouts();
    assert_eq!(names.len(), layouts.len());
    for (name, l) in names.iter().zip(&layouts) {
        assert_eq!(*name, l.type_name);
        assert!(name.ends_with(&format!("/v{LAYOUT_VERSION}")), "{name}");
    }
    assert_eq!(
        service_name("grasp-2d-12", "predict"),
        "latticedb/grasp-2d-12/predict"
    );
    for code in 0..10 {
        let s = Status::from_code(code);
        assert!(!s.describe().is_empty());
        if code <= 8 {
            assert_eq!(s as u32, code);
        }
    }
}
