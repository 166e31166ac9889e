//! Sealed cache files: a body with the BLAKE3 hash of its JSON, so a resume
//! trusts only what the tool wrote (a cache file edited or cut short is
//! ignored and its work done again), as chunk files are checked.

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

#[derive(Serialize, serde::Deserialize)]
struct Sealed<T> {
    hash: String,
    body: T,
}

fn hash_of<T: Serialize>(body: &T) -> Option<String> {
    serde_json::to_string(body).ok().map(|t| blake3::hash(t.as_bytes()).to_hex().to_string())
}

/// `body` as sealed JSON text.
pub fn seal<T: Serialize>(body: &T) -> serde_json::Result<String> {
    let hash = hash_of(body).unwrap_or_default();
    serde_json::to_string(&Sealed { hash, body })
}

/// The body of sealed JSON `text`, if it parses and its hash holds.
pub fn unseal<T: Serialize + DeserializeOwned>(text: &str) -> Option<T> {
    let s: Sealed<T> = serde_json::from_str(text).ok()?;
    (hash_of(&s.body)? == s.hash).then_some(s.body)
}

/// The bodies of the sealed files in `dir` that `mine` picks (a file that
/// cannot be read, or whose seal does not hold, is left out), in no order.
pub fn read_dir<T: Serialize + DeserializeOwned>(dir: &Path, mine: fn(&std::fs::DirEntry) -> bool) -> Vec<T> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    entries
        .flatten()
        .filter(mine)
        .filter_map(|e| std::fs::read_to_string(e.path()).ok())
        .filter_map(|t| unseal(&t))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_edited_body_is_not_trusted() {
        let text = seal(&(7u64, vec![1u64, 2, 3], "a".to_string())).unwrap();
        assert_eq!(unseal::<(u64, Vec<u64>, String)>(&text), Some((7, vec![1, 2, 3], "a".into())));
        let edited = text.replace("[1,2,3]", "[1,2,4]");
        assert_ne!(edited, text);
        assert_eq!(unseal::<(u64, Vec<u64>, String)>(&edited), None);
        assert_eq!(unseal::<(u64, Vec<u64>, String)>(&text[..text.len() - 2]), None);
    }
}
