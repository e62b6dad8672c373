//! Reading a user-named file with a hard size cap.
//!
//! `std::fs::read` trusts the file: a FIFO blocks forever (already in `open`),
//! `/dev/zero` or `/proc/...` report size 0 and then read until memory runs out,
//! and a file that grows between `metadata` and `read` slips past a size check.
//! Here the file is opened non-blocking (so a FIFO without a writer cannot hang
//! the open), the *opened handle* is checked to be a regular file, and at most
//! `cap + 1` bytes are ever read, whatever the metadata says.

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;
use thiserror::Error;

/// Why a capped read failed.
#[derive(Debug, Error)]
pub enum ReadError {
    /// The OS refused (missing, permission, ...): the kind is kept for callers
    /// that map it (Python's FileNotFoundError, PermissionError, ...).
    #[error("cannot read `{path}`: {source}")]
    Io {
        /// The path given.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not a regular file (directory, FIFO, device, socket).
    #[error("`{path}` is {kind}; expected a regular file")]
    NotRegular {
        /// The path given.
        path: String,
        /// What it is, e.g. "a directory".
        kind: &'static str,
    },
    /// Longer than the cap.
    #[error("`{path}` is larger than {cap} bytes; expected at most {cap} bytes")]
    TooLarge {
        /// The path given.
        path: String,
        /// Cap, bytes.
        cap: u64,
    },
}

impl ReadError {
    /// The `std::io::ErrorKind` this maps to (for Python's OSError subclasses).
    pub fn kind(&self) -> std::io::ErrorKind {
        match self {
            ReadError::Io { source, .. } => source.kind(),
            ReadError::NotRegular {
                kind: "a directory",
                ..
            } => std::io::ErrorKind::IsADirectory,
            ReadError::NotRegular { .. } => std::io::ErrorKind::InvalidInput,
            ReadError::TooLarge { .. } => std::io::ErrorKind::FileTooLarge,
        }
    }
}

fn describe(ft: std::fs::FileType) -> &'static str {
    if ft.is_dir() {
        "a directory"
    } else if ft.is_fifo() {
        "a FIFO (named pipe)"
    } else if ft.is_char_device() {
        "a character device"
    } else if ft.is_block_device() {
        "a block device"
    } else if ft.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Opens `path` for reading and checks, on the open handle, that it is a regular file.
pub fn open_regular(path: &Path) -> Result<File, ReadError> {
    let shown = || path.display().to_string();
    // O_NONBLOCK: opening a FIFO for reading would otherwise block until a writer
    // appears. It has no effect on reads of regular files, the only ones we do.
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|source| ReadError::Io {
            path: shown(),
            source,
        })?;
    let ft = file
        .metadata()
        .map_err(|source| ReadError::Io {
            path: shown(),
            source,
        })?
        .file_type();
    if !ft.is_file() {
        return Err(ReadError::NotRegular {
            path: shown(),
            kind: describe(ft),
        });
    }
    Ok(file)
}

/// Reads all of the regular file `path`, refusing it once more than `cap` bytes arrive.
pub fn read_capped(path: &Path, cap: u64) -> Result<Vec<u8>, ReadError> {
    let file = open_regular(path)?;
    let mut bytes = Vec::new();
    // take(cap + 1): one byte past the cap proves the file is too large without
    // ever holding more than cap + 1 bytes.
    file.take(cap.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|source| ReadError::Io {
            path: path.display().to_string(),
            source,
        })?;
    if bytes.len() as u64 > cap {
        return Err(ReadError::TooLarge {
            path: path.display().to_string(),
            cap,
        });
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dev_zero_and_directories_are_refused_at_once() {
        let e = read_capped(Path::new("/dev/zero"), 16).unwrap_err();
        assert_eq!(
            e.to_string(),
            "`/dev/zero` is a character device; expected a regular file"
        );
        let e = read_capped(Path::new("/"), 16).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::IsADirectory);
        let e = read_capped(Path::new("/nonexistent/x"), 16).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::NotFound);
    }

    #[test]
    fn fifo_is_refused_without_blocking() {
        let dir = std::env::temp_dir().join(format!("extender-fifo-{}", std::process::id()));
        let _ = std::fs::remove_file(&dir);
        let c = std::ffi::CString::new(dir.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read_capped(&dir, 16).unwrap_err();
        std::fs::remove_file(&dir).unwrap();
        assert!(e.to_string().contains("a FIFO"), "{e}");
    }

    #[test]
    fn cap_is_exact() {
        let p = std::env::temp_dir().join(format!("extender-cap-{}", std::process::id()));
        std::fs::write(&p, b"12345").unwrap();
        assert_eq!(read_capped(&p, 5).unwrap(), b"12345");
        let e = read_capped(&p, 4).unwrap_err();
        std::fs::remove_file(&p).unwrap();
        assert!(matches!(e, ReadError::TooLarge { cap: 4, .. }), "{e}");
    }
}
