//! Small shared helpers: atomic file writes, SHA-256 in hex, a file's identity.

use std::io::Write;
use std::path::Path;

/// Writes `data` to `path` atomically: a temporary file in the same folder,
/// fsynced, then renamed over the target.
pub fn write_atomic(path: &Path, data: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(data)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path).inspect_err(|_| {
        // Best-effort cleanup; the rename's error is the one returned.
        std::fs::remove_file(&tmp).ok();
    })
}

/// SHA-256 of `data` as 64 lowercase hex digits.
pub fn sha256_hex(data: &[u8]) -> String {
    use sha2::Digest;
    hex(&sha2::Sha256::digest(data))
}

/// Bytes as lowercase hex digits.
pub fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(char::from(DIGITS[usize::from(b >> 4)]));
        s.push(char::from(DIGITS[usize::from(b & 0x0f)]));
    }
    s
}

/// Which file something came from: its name and the SHA-256 of its bytes.
#[derive(Debug, Clone, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct FileIdentity {
    /// The file name as given (a path, or a description for generated content).
    pub file: String,
    /// SHA-256 of the file's bytes, hex.
    pub sha256: String,
}

impl FileIdentity {
    /// The identity of bytes known by `name`.
    pub fn of_bytes(name: impl Into<String>, data: &[u8]) -> Self {
        Self {
            file: name.into(),
            sha256: sha256_hex(data),
        }
    }

    /// Reads a file and names it as given.
    pub fn of_file(path: &Path) -> std::io::Result<Self> {
        Ok(Self::of_bytes(
            path.display().to_string(),
            &std::fs::read(path)?,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::chain;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read x")]
    struct Outer(#[source] std::io::Error);

    #[derive(Debug, thiserror::Error)]
    #[error("foreign: {0}")]
    struct Repeats(#[source] std::io::Error);

    #[test]
    fn a_chain_names_each_cause_once() {
        let io = || std::io::Error::from(std::io::ErrorKind::NotFound);
        assert_eq!(chain(&Outer(io())), "cannot read x: entity not found");
        assert_eq!(chain(&Repeats(io())), "foreign: entity not found");
    }

    #[test]
    fn sha256_of_abc_is_the_fips_vector() {
        assert_eq!(
            super::sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}

/// An error and its causes, joined by ": " (as the binary's edge prints
/// its errors). This crate's errors name only themselves in their `Display` and
/// keep the cause as their `source`, so a message shown to a person (an
/// event's or an alarm's reason) is printed through this. Some other
/// crates' errors (rumqttc's) also print their cause; a cause whose text
/// is already in the message is left out.
#[derive(Debug, Clone, Copy)]
pub struct Chain<'a, E: std::error::Error + ?Sized>(pub &'a E);

impl<E: std::error::Error + ?Sized> std::fmt::Display for Chain<'_, E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut text = self.0.to_string();
        let mut cause = self.0.source();
        while let Some(c) = cause {
            let s = c.to_string();
            if !text.contains(&s) {
                text.push_str(": ");
                text.push_str(&s);
            }
            cause = c.source();
        }
        f.write_str(&text)
    }
}

/// [`Chain`] as a string: the error and its causes joined by ": ".
pub fn chain<E: std::error::Error + ?Sized>(e: &E) -> String {
    Chain(e).to_string()
}
