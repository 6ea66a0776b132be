//! Writers: one file per output kind. Writers build bytes; [`write_atomic`] puts them on
//! disk through a temporary file and a rename, so a failed run never leaves half a file.

pub mod cache;
pub mod gltf;
pub mod preview;
pub mod usd;

use crate::ConvertError;
use std::io::Write;
use std::path::Path;

/// The folder a file path lives in (`.` for a bare name), where its temporary file goes.
pub fn parent_dir(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Writes `bytes` to `path` via `path.tmp-<pid>` + rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ConvertError> {
    let err = |e: std::io::Error| ConvertError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let dir = parent_dir(path);
    let name = path.file_name().ok_or_else(|| ConvertError::Write {
        path: path.to_path_buf(),
        message: "not a file name".into(),
    })?;
    let tmp = dir.join(format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(err)
}
