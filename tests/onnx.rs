//! The ONNX detector through a real ONNX Runtime on a generated model with known outputs
//! (`tests/models/yolo_test.onnx`, from `scripts/make_test_models.py`).
//!
//! ONNX Runtime comes from the `onnxruntime` wheel (`ORT_DYLIB_PATH`). Without it the test
//! says so and skips — unless `HISTNAV_REQUIRE_ORT=1` (set by `.ci/run`), where it fails.

use histnav::oracle::detector::Detector;
use histnav::oracle::env::Frame;
use histnav::oracle::onnx::OnnxDetector;
use histnav::sim::category::Category;
use std::path::Path;
use std::sync::Arc;

fn runtime_available() -> bool {
    match histnav::oracle::onnx::environment() {
        Ok(_) => true,
        Err(e) => {
            if std::env::var("HISTNAV_REQUIRE_ORT").as_deref() == Ok("1") {
                panic!("HISTNAV_REQUIRE_ORT=1 but {e}");
            }
            eprintln!("SKIPPED: {e}");
            false
        }
    }
}

#[test]
fn yolo_detector_through_onnxruntime() {
    if !runtime_available() {
        return;
    }
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models/yolo_test.onnx");
    let mut det = OnnxDetector::load(&model).expect("the test model loads");
    assert!(det.id().starts_with("onnx-detector/"));
    // A 128×64 frame: letterboxed into 64×64 with 16 px bars above and below.
    let frame = Arc::new(Frame::blank(128, 64));
    let d = det.detect(&frame).unwrap();
    // Row 0 survives (couch → sofa); row 1 is its NMS duplicate; row 2 is a person (not a
    // target); row 3 is below the confidence threshold.
    assert_eq!(d.len(), 1, "{d:?}");
    assert_eq!(d[0].category, Category::Sofa);
    assert!((d[0].confidence - 0.9).abs() < 1e-6);
    assert_eq!(d[0].bbox, [44.0, 22.0, 84.0, 42.0]);
    // Deterministic: the same frame, the same answer.
    assert_eq!(det.detect(&frame).unwrap(), d);
    // A missing model is a clear error, not a panic.
    let e = OnnxDetector::load(Path::new("/nonexistent/model.onnx")).err().expect("fails");
    assert!(e.to_string().contains("/nonexistent/model.onnx"), "{e}");
}
