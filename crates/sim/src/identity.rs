//! Which scene ran: a hash over the MJCF file and every file it pulls in.
//!
//! Why: `--scene` lets a user run any MJCF, and a result must never be labelled push-v1 when a
//! modified scene produced it. Every run records this identity; only the shipped scene's hash
//! ([`SHIPPED_SCENE_SHA256`], pinned and tested) may be called push-v1.
//!
//! What the hash covers: SHA-256 over, for the scene file and then every file it references
//! (`file="…"` attributes of `<include>`, `<mesh>`, `<texture>`, `<hfield>`, `<skin>`,
//! `<model>`, outside XML comments, in document order, included files scanned in turn), each
//! file's path relative to the scene's folder, a NUL byte, its length (u64, little-endian) and
//! its bytes. Asset paths resolve against `<compiler assetdir|meshdir|texturedir>` as MuJoCo
//! does; includes against the scene's folder.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::SimError;

/// SHA-256 of `models/push/scene.xml` as shipped (see the module docs for what it covers).
/// Changing the scene changes this hash: a test pins it, so the change is deliberate and the
/// task version is revisited with it.
pub const SHIPPED_SCENE_SHA256: &str = "d6813758e5f336ca94523952f8516e342bcd56c78e25156a1d32dfcf47a3c36f";

/// The identity of a scene: its hash and the files it covers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneIdentity {
    /// Hex SHA-256 (module docs).
    pub sha256: String,
    /// Files covered, relative to the scene's folder, the scene file first.
    pub files: Vec<String>,
}

impl SceneIdentity {
    /// Hashes `scene` and every file it references.
    pub fn of(scene: &Path) -> Result<Self, SimError> {
        let base = scene.parent().unwrap_or(Path::new(".")).to_path_buf();
        let mut files: Vec<PathBuf> = Vec::new();
        let mut queue = vec![scene.to_path_buf()];
        let mut dirs = AssetDirs::default();
        let mut hasher = Sha256::new();
        while let Some(file) = queue.pop() {
            if files.contains(&file) {
                continue;
            }
            let bytes = std::fs::read(&file)
                .map_err(|e| SimError::Load { path: file.clone(), message: format!("cannot read: {e}") })?;
            let rel = relative(&file, &base);
            hasher.update(rel.as_bytes());
            hasher.update([0u8]);
            hasher.update((bytes.len() as u64).to_le_bytes());
            hasher.update(&bytes);
            files.push(file.clone());
            if is_xml(&file) {
                let text = String::from_utf8_lossy(&bytes);
                let text = strip_comments(&text);
                dirs.update(&text);
                // Push in reverse so the queue pops them in document order.
                let mut refs: Vec<PathBuf> = references(&text)
                    .into_iter()
                    .map(|(element, f)| {
                        let dir = if element == "include" {
                            base.clone()
                        } else {
                            dirs.for_element(&element, &base)
                        };
                        dir.join(f)
                    })
                    .collect();
                refs.reverse();
                queue.extend(refs);
            }
        }
        Ok(Self {
            sha256: hex(&hasher.finalize()),
            files: files.iter().map(|f| relative(f, &base)).collect(),
        })
    }

    /// True when this is the scene push-v1 is defined on.
    pub fn is_shipped(&self) -> bool {
        self.sha256 == SHIPPED_SCENE_SHA256
    }

    /// The task name a result on this scene may carry: `push-v1` for the shipped scene, else
    /// `push-v1 on a modified scene (sha256 …)` — never plain push-v1.
    pub fn task_label(&self, task: &str) -> String {
        if self.is_shipped() {
            task.to_string()
        } else {
            format!("{task} on a modified scene (sha256 {})", &self.sha256[..12.min(self.sha256.len())])
        }
    }
}

#[derive(Debug, Default)]
struct AssetDirs {
    asset: Option<String>,
    mesh: Option<String>,
    texture: Option<String>,
}

impl AssetDirs {
    fn update(&mut self, xml: &str) {
        for tag in tags(xml, "compiler") {
            if let Some(v) = attribute(tag, "assetdir") {
                self.asset = Some(v.to_string());
            }
            if let Some(v) = attribute(tag, "meshdir") {
                self.mesh = Some(v.to_string());
            }
            if let Some(v) = attribute(tag, "texturedir") {
                self.texture = Some(v.to_string());
            }
        }
    }

    fn for_element(&self, element: &str, base: &Path) -> PathBuf {
        let specific = match element {
            "mesh" | "skin" | "hfield" => self.mesh.as_ref(),
            "texture" => self.texture.as_ref(),
            _ => None,
        };
        match specific.or(self.asset.as_ref()) {
            Some(d) => base.join(d),
            None => base.to_path_buf(),
        }
    }
}

fn is_xml(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml"))
}

fn relative(file: &Path, base: &Path) -> String {
    file.strip_prefix(base).unwrap_or(file).to_string_lossy().into_owned()
}

fn strip_comments(xml: &str) -> String {
    let mut out = String::with_capacity(xml.len());
    let mut rest = xml;
    while let Some(start) = rest.find("<!--") {
        out.push_str(&rest[..start]);
        match rest[start..].find("-->") {
            Some(end) => rest = &rest[start + end + 3..],
            None => return out,
        }
    }
    out.push_str(rest);
    out
}

/// The start tags `<name …>` in `xml`, as the text between `<name` and `>`.
fn tags<'a>(xml: &'a str, name: &str) -> Vec<&'a str> {
    let open = format!("<{name}");
    xml.match_indices(open.as_str())
        .filter_map(|(i, _)| {
            let after = &xml[i + open.len()..];
            let next = after.chars().next()?;
            if !(next.is_whitespace() || next == '/' || next == '>') {
                return None;
            }
            after.find('>').map(|end| &after[..end])
        })
        .collect()
}

/// The value of `name="…"` (or `'…'`) in a tag's text.
fn attribute<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let mut search = tag;
    loop {
        let i = search.find(name)?;
        let before_ok = i == 0 || search[..i].ends_with(char::is_whitespace);
        let after = search[i + name.len()..].trim_start();
        if before_ok && let Some(value) = after.strip_prefix('=') {
            let value = value.trim_start();
            let quote = value.chars().next()?;
            if quote == '"' || quote == '\'' {
                let body = &value[1..];
                return body.find(quote).map(|end| &body[..end]);
            }
        }
        search = &search[i + name.len()..];
    }
}

/// `(element, file)` for every element that references a file, in document order.
fn references(xml: &str) -> Vec<(String, String)> {
    const ELEMENTS: [&str; 6] = ["include", "mesh", "texture", "hfield", "skin", "model"];
    let mut found: Vec<(usize, String, String)> = Vec::new();
    for element in ELEMENTS {
        let open = format!("<{element}");
        for (i, _) in xml.match_indices(&open) {
            let after = &xml[i + open.len()..];
            if !after.starts_with(char::is_whitespace) {
                continue;
            }
            if let Some(end) = after.find('>')
                && let Some(file) = attribute(&after[..end], "file")
            {
                found.push((i, element.to_string(), file.to_string()));
            }
        }
    }
    found.sort_by_key(|(i, _, _)| *i);
    found.into_iter().map(|(_, e, f)| (e, f)).collect()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn references_skip_comments_and_keep_document_order() {
        let xml = strip_comments(
            r#"<mujoco><!-- <include file="ghost.xml"/> --><include file="a.xml"/>
               <asset><mesh name="m" file='b.stl'/><texture file="c.png"/></asset></mujoco>"#,
        );
        let refs = references(&xml);
        assert_eq!(
            refs,
            vec![
                ("include".into(), "a.xml".into()),
                ("mesh".into(), "b.stl".into()),
                ("texture".into(), "c.png".into())
            ]
        );
    }
}
