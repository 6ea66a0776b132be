//! `--preview` renders a real picture headless (pyvista off-screen), and a batch with
//! `--previews` writes one per asset plus an index page.

mod common;

use common::{golden_dir, rigmo};
use std::path::Path;

/// Decodes the PNG and checks its size and that it is not blank: a fair share of pixels
/// differ from the background and there are many distinct colours.
fn assert_real_picture(path: &Path, width: u32, height: u32) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (width, height), "{}", path.display());
    let channels = info.color_type.samples();
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks(channels).collect();
    let background = pixels[0];
    let drawn = pixels.iter().filter(|p| p[..3] != background[..3]).count();
    let colours: std::collections::HashSet<&[u8]> = pixels.iter().copied().collect();
    assert!(
        drawn * 20 > pixels.len(),
        "{}: only {drawn} of {} pixels drawn",
        path.display(),
        pixels.len()
    );
    assert!(colours.len() > 50, "{}: only {} colours", path.display(), colours.len());
}

#[test]
fn preview_is_a_real_picture_of_the_right_size() {
    let d = common::tmp("preview", "picture");
    let o = rigmo()
        .args([
            "convert",
            golden_dir().join("fox_walk").to_str().unwrap(),
            "-q",
            "--bones",
            "8",
            "-o",
        ])
        .arg(d.join("fox.glb"))
        .arg("--preview")
        .arg(d.join("fox.png"))
        .arg("--report")
        .arg(d.join("r.json"))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "preview failed (needs pyvista: python3 -m pip install -r tools/requirements.txt): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_real_picture(&d.join("fox.png"), 1500, 500);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("r.json")).unwrap()).unwrap();
    assert!(report["sizes"]["outputs"].as_array().unwrap().iter().any(|o| o["format"] == "png"));
    // No temporary files are left beside the picture.
    let left: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(left.iter().all(|n| !n.contains(".tmp-")), "{left:?}");

    // Batch: a picture per asset and one page that shows them.
    let root = d.join("in");
    std::fs::create_dir_all(root.join("a")).unwrap();
    for f in ["anim.pc2", "mesh.obj", "meta.json"] {
        std::fs::copy(golden_dir().join("flag_md2").join(f), root.join("a").join(f)).unwrap();
    }
    let o = rigmo()
        .arg("convert")
        .arg(&root)
        .arg("-o")
        .arg(d.join("out"))
        .args(["-q", "--bones", "4", "--previews"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_real_picture(&d.join("out/a/anim.png"), 1500, 500);
    let page = std::fs::read_to_string(d.join("out/index.html")).unwrap();
    assert!(page.contains("<img src=\"a/anim.png\"") && page.contains("E_RMS"), "{page}");
}
