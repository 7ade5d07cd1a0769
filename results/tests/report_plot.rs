//! Figures: every family renders from a small synthetic sweep (written in
//! the results layout with the hdf5 crate) into non-trivial PNG and SVG
//! files.

use capfarm_results::plot::{plot_all, ImageFormat};
use capfarm_results::report::load;
use capfarm_results::report::synth::{write, SynthSpec};

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

fn png_size(bytes: &[u8]) -> (u32, u32) {
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    assert_eq!(&bytes[12..16], b"IHDR");
    (be(16), be(20))
}

#[test]
fn every_family_renders_png_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("small.h5");
    let mut spec = SynthSpec::navigation(5, 200);
    spec.undone_in_first = 2;
    write(&h5, &spec).unwrap();
    let sweep = load(&h5).unwrap();
    let out = std::env::var_os("CAPFARM_FIGURES_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| dir.path().join("figures"));
    let files = plot_all(&sweep, &out, &[ImageFormat::Png, ImageFormat::Svg], false).unwrap();
    // 3 estimators × (precision_recall, accuracy_hamming, return_steps,
    // 3 belief figures), plus the early beliefs (Figs. 5.20, 5.21), each as
    // PNG and SVG.
    assert_eq!(files.len(), (3 * 6 + 1) * 2);
    for family in [
        "precision_recall_",
        "accuracy_hamming_",
        "beliefs_",
        "return_steps_",
    ] {
        assert!(
            files
                .iter()
                .any(|f| f.file_name().unwrap().to_string_lossy().starts_with(family)),
            "{family}"
        );
    }
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        match f.extension().unwrap().to_str().unwrap() {
            "png" => {
                assert_eq!(bytes[..8], PNG_SIGNATURE, "{}", f.display());
                assert!(
                    bytes.len() > 20_000,
                    "{}: {} bytes",
                    f.display(),
                    bytes.len()
                );
                let (w, h) = png_size(&bytes);
                assert!(w >= 1000 && h >= 400, "{}: {w}×{h}", f.display());
            }
            "svg" => {
                let text = String::from_utf8(bytes).unwrap();
                assert!(text.starts_with("<svg"), "{}", f.display());
                let labels = text.matches("<text").count();
                assert!(labels > 30, "{}: {labels} text elements", f.display());
                assert!(text.contains("Episode"));
            }
            other => panic!("unexpected file type {other}"),
        }
    }
    // The interrupted configuration (0000: init 11, caps 11, action, rl)
    // shows its n in the return/steps legend of EST-Action.
    let svg = std::fs::read_to_string(out.join("return_steps_action.svg")).unwrap();
    assert!(
        svg.contains("[interrupted: n in captions]"),
        "title marks the interrupted sweep"
    );
    assert!(svg.contains("n=3/5"), "captions show n");
}

#[test]
fn unwritable_out_is_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("small.h5");
    write(&h5, &SynthSpec::navigation(2, 40)).unwrap();
    let sweep = load(&h5).unwrap();
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, b"x").unwrap();
    let e = plot_all(&sweep, &blocker.join("sub"), &[ImageFormat::Png], false)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("cannot create"), "{e}");
    assert!(!e.contains('\n'));
}
