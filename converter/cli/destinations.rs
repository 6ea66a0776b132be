//! The paths a command will write, checked before any work: a solve can take minutes on a
//! large mesh, and it should not end in exit 5 over a missing folder, nor write a report
//! over the cache it reports on.

use rigmo_converter::writers::parent_dir;
use rigmo_converter::ConvertError;
use std::path::{Path, PathBuf};

/// What a destination is: one file, or a folder of files whose names `writes` accepts.
#[derive(Clone, Copy)]
pub(crate) enum Shape {
    File,
    Folder { writes: fn(&str) -> bool },
}

/// One path a command writes, and the option that named it (for the error message).
pub(crate) struct Destination {
    pub path: PathBuf,
    pub option: &'static str,
    pub shape: Shape,
}

impl Destination {
    pub fn file(path: &Path, option: &'static str) -> Self {
        Destination {
            path: path.to_path_buf(),
            option,
            shape: Shape::File,
        }
    }
}

/// The names an OBJ-folder output writes: `frame_0.obj`, `frame_07.obj`, ...
pub(crate) fn is_frame_file(name: &str) -> bool {
    name.strip_prefix("frame_")
        .and_then(|s| s.strip_suffix(".obj"))
        .is_some_and(|digits| !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()))
}

/// What a run reads, for [`check`]: the files `--deps` lists and the input path itself, so
/// that an OBJ-folder input (or a folder holding one cache) is never written into.
pub(crate) fn read_paths(input: &Path, deps: &[PathBuf]) -> Vec<PathBuf> {
    let mut all = deps.to_vec();
    all.push(input.to_path_buf());
    all
}

/// Where `path` is or will be: resolved through links and `..` as far as it exists, so that
/// `a.glb` and `./x/../a.glb` compare equal before either is written.
fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    match (parent_dir(path).canonicalize(), path.file_name()) {
        (Ok(dir), Some(name)) => dir.join(name),
        _ => path.to_path_buf(),
    }
}

fn refuse(d: &Destination, reason: String) -> ConvertError {
    ConvertError::Rig {
        path: d.path.clone(),
        source: rigmo::RigError::InvalidOption { name: d.option, reason },
    }
}

fn cannot_write(path: &Path, message: String) -> ConvertError {
    ConvertError::Write {
        path: path.to_path_buf(),
        message,
    }
}

/// Refuses destinations that would overwrite one of `inputs`, each other, or one of
/// `written_elsewhere` (paths the run writes later, in folders it has not made yet: a
/// batch's per-asset outputs) (exit 2), and ones that cannot be written: a missing folder,
/// a file path that is a folder, a folder that takes no new file (exit 5).
pub(crate) fn check(inputs: &[PathBuf], written_elsewhere: &[PathBuf], destinations: &[Destination]) -> Result<(), ConvertError> {
    let inputs: Vec<PathBuf> = inputs.iter().filter_map(|p| p.canonicalize().ok()).collect();
    let mut seen: Vec<(PathBuf, &Destination)> = Vec::new();
    for d in destinations {
        let at = resolved(&d.path);
        if let Some(other) = written_elsewhere.iter().find(|o| resolved(o) == at) {
            return Err(refuse(d, format!("would overwrite the output {}", other.display())));
        }
        let clobbered = inputs.iter().find(|i| match d.shape {
            Shape::File => **i == at,
            Shape::Folder { writes } => {
                **i == at || (i.parent() == Some(at.as_path()) && i.file_name().is_some_and(|n| writes(&n.to_string_lossy())))
            }
        });
        if let Some(input) = clobbered {
            let what = if input.is_dir() {
                "write into the input folder"
            } else {
                "overwrite the input file"
            };
            return Err(refuse(d, format!("would {what} {}", input.display())));
        }
        if let Some((_, earlier)) = seen.iter().find(|(p, _)| *p == at) {
            return Err(refuse(
                d,
                format!(
                    "names the same file as an earlier --{}: each written path must be different",
                    earlier.option
                ),
            ));
        }
        seen.push((at, d));
        check_writable(&d.path, d.shape)?;
    }
    Ok(())
}

/// A file destination needs an existing folder that takes a new file; a folder destination
/// must not be a file. Folders an output creates are created when it is written.
pub(crate) fn check_writable(path: &Path, shape: Shape) -> Result<(), ConvertError> {
    if let Shape::Folder { .. } = shape {
        if path.exists() && !path.is_dir() {
            return Err(cannot_write(path, "exists and is not a folder".into()));
        }
        // The folder is made when it is written, which fails where a file stands in its way.
        if let Some(file) = path.ancestors().skip(1).find(|a| a.exists()).filter(|a| !a.is_dir()) {
            return Err(cannot_write(path, format!("{} is not a folder", file.display())));
        }
        return Ok(());
    }
    if path.is_dir() {
        return Err(cannot_write(path, "is a folder, not a file".into()));
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        let what = if dir.exists() { "is not a folder" } else { "does not exist" };
        return Err(cannot_write(path, format!("{} {what}", dir.display())));
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    probe_folder(dir, &name, path)
}

/// Creates and at once removes a file in `dir`, which finds a read-only folder before the
/// work rather than after; a failure is reported against `path`.
pub(crate) fn probe_folder(dir: &Path, name: &str, path: &Path) -> Result<(), ConvertError> {
    let probe = dir.join(format!(".{name}.probe-{}", std::process::id()));
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(cannot_write(path, format!("cannot create a file in {}: {e}", dir.display()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rigmo-destinations-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn frame_file_names_are_the_obj_folder_writers() {
        assert!(is_frame_file("frame_0.obj"));
        assert!(is_frame_file("frame_0123.obj"));
        assert!(!is_frame_file("frame_.obj"));
        assert!(!is_frame_file("frame_1a.obj"));
        assert!(!is_frame_file("mesh.obj"));
    }

    #[test]
    fn refuses_an_input_a_repeat_and_a_missing_folder_and_leaves_no_probe() {
        let dir = scratch("refuse");
        let cache = dir.join("anim.pc2");
        std::fs::write(&cache, b"x").unwrap();
        std::fs::write(dir.join("frame_3.obj"), b"v 0 0 0\n").unwrap();
        let inputs = vec![cache.clone(), dir.join("frame_3.obj")];
        let err = check(&inputs, &[], &[Destination::file(&cache, "report")]).unwrap_err();
        assert_eq!(err.exit_code(), 2);
        assert!(
            err.to_string().contains("invalid option report: would overwrite the input file"),
            "{err}"
        );
        let folder = Destination {
            path: dir.clone(),
            option: "output",
            shape: Shape::Folder { writes: is_frame_file },
        };
        assert_eq!(check(&inputs, &[], &[folder]).unwrap_err().exit_code(), 2);
        // An OBJ folder written into an input folder would add frames to that input.
        let into_input = Destination {
            path: dir.clone(),
            option: "output",
            shape: Shape::Folder { writes: is_frame_file },
        };
        let err = check(&read_paths(&dir, std::slice::from_ref(&cache)), &[], &[into_input]).unwrap_err();
        assert!(err.to_string().contains("would write into the input folder"), "{err}");
        let a = dir.join("a.glb");
        let again = dir.join("sub").join("..").join("a.glb");
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let err = check(
            &inputs,
            &[],
            &[Destination::file(&a, "output"), Destination::file(&again, "report")],
        )
        .unwrap_err();
        assert!(err.to_string().contains("the same file as an earlier --output"), "{err}");
        let missing = dir.join("no-such-folder").join("a.glb");
        let err = check(&inputs, &[], &[Destination::file(&missing, "output")]).unwrap_err();
        assert_eq!(err.exit_code(), 5);
        assert!(err.to_string().contains("does not exist"), "{err}");
        assert_eq!(
            check(&inputs, &[], &[Destination::file(&dir.join("sub"), "output")])
                .unwrap_err()
                .exit_code(),
            5
        );
        let under_a_file = Destination {
            path: cache.join("frames"),
            option: "output",
            shape: Shape::Folder { writes: is_frame_file },
        };
        let err = check(&[], &[], &[under_a_file]).unwrap_err();
        assert!(err.to_string().contains("anim.pc2 is not a folder"), "{err}");
        check(
            &inputs,
            &[],
            &[Destination::file(&a, "output"), Destination::file(&dir.join("a.json"), "report")],
        )
        .unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["anim.pc2", "frame_3.obj", "sub"], "the checks wrote nothing");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
