//! The physics rooms never import the shells (the product's design): the
//! model, deposit and plot code, and the units they share, must not name
//! `cli` or `tui`.

use std::path::Path;

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn physics_rooms_do_not_import_the_shells() {
    let mut files = vec![Path::new("src/units.rs").to_path_buf()];
    for room in [
        "model",
        "deposit",
        "plot",
        "dem",
        "analysis",
        "network",
        "calibrate",
        "store",
    ] {
        let dir = Path::new("src").join(room);
        if dir.exists() {
            rust_files(&dir, &mut files);
        }
    }
    assert!(files.len() > 5, "found the physics rooms");
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        for shell in ["crate::cli", "crate::tui", "dustcake::cli", "dustcake::tui"] {
            assert!(!text.contains(shell), "{} imports {shell}", file.display());
        }
    }
}
