//! rz_node's normal dependencies stay free of the training CLI: no `rz_train` (nor what it
//! pulls in for plots and progress bars). The run and adversary folder formats come from
//! `rz_store` instead (issue 30).

use std::path::Path;
use std::process::Command;

/// The crates of `cargo tree -p rz_node -e normal`, one per line, as `name vX.Y.Z ...`.
fn normal_dependency_tree() -> String {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("rz_node sits in the workspace root");
    let out = Command::new(env!("CARGO"))
        .current_dir(workspace)
        .args([
            "tree",
            "--offline",
            "-p",
            "rz_node",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}

#[test]
fn rz_node_does_not_depend_on_the_training_cli() {
    let tree = normal_dependency_tree();
    let crates: Vec<&str> = tree
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    // Not vacuous: the tree lists rz_node's own crates.
    for needed in ["rz_node", "rz_core", "rz_store", "rz_msgs", "rz_bags"] {
        assert!(crates.contains(&needed), "{needed} missing from:\n{tree}");
    }
    for banned in ["rz_train", "plotters", "indicatif"] {
        assert!(
            !tree.lines().any(|l| l.starts_with(banned)),
            "rz_node depends on {banned}:\n{tree}"
        );
    }
}
