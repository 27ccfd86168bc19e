//! Darknet `.cfg` text → sections of `key=value` options, each with its line number.
//!
//! Follows darknet's `read_cfg` (AlexeyAB `src/parser.c`): whitespace is removed anywhere in a
//! line (`strip`), empty lines and lines starting with `#` or `;` are comments, `[name]` opens a
//! section and every other line must be `key=value`. Two deliberate differences, both stricter:
//! a line without `=` or an option before the first section is an error (darknet prints a
//! warning and goes on), and a `#` after a value starts a comment (darknet's `atoi` would stop
//! there anyway). A key given twice in a section keeps its first value, as darknet's
//! `option_find` does; the repeat is reported by [`CfgSection::duplicate_keys`].
// Parses input-derived data: no indexing that could panic (see HOSTILE_INPUTS.md).
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]

use crate::error::CfgError;

/// One `key=value` line of a section.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CfgOption {
    /// The key, whitespace removed.
    pub key: String,
    /// The value, whitespace removed.
    pub value: String,
    /// 1-based line number in the cfg text.
    pub line: usize,
}

/// One `[section]` with its options in file order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CfgSection {
    /// Section name without brackets, lower-cased (darknet compares names case-sensitively,
    /// but every published cfg uses lower case).
    pub name: String,
    /// 1-based line number of the `[name]` header.
    pub line: usize,
    /// Options in file order.
    pub options: Vec<CfgOption>,
}

impl CfgSection {
    /// The first option with this key, as darknet's `option_find` returns it.
    pub fn find(&self, key: &str) -> Option<&CfgOption> {
        self.options.iter().find(|o| o.key == key)
    }

    /// The repeated occurrences of keys that appear more than once (only the first occurrence
    /// is used), in file order. Linear in the number of options.
    pub fn duplicate_keys(&self) -> Vec<&CfgOption> {
        let mut seen = std::collections::HashSet::with_capacity(self.options.len());
        self.options
            .iter()
            .filter(|o| !seen.insert(o.key.as_str()))
            .collect()
    }
}

/// Parses cfg bytes. Rejects non-UTF-8 and NUL bytes (binary garbage) with the offending line.
pub fn parse_cfg_bytes(bytes: &[u8]) -> Result<Vec<CfgSection>, CfgError> {
    let line_at = |offset: usize| 1 + bytes.iter().take(offset).filter(|&&b| b == b'\n').count();
    if let Some(pos) = bytes.iter().position(|&b| b == 0) {
        return Err(CfgError::Binary { line: line_at(pos) });
    }
    match std::str::from_utf8(bytes) {
        Ok(text) => parse_cfg(text),
        Err(e) => Err(CfgError::Binary {
            line: line_at(e.valid_up_to()),
        }),
    }
}

/// Parses cfg text into sections.
pub fn parse_cfg(text: &str) -> Result<Vec<CfgSection>, CfgError> {
    let mut sections: Vec<CfgSection> = Vec::new();
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        if raw.contains('\0') {
            return Err(CfgError::Binary { line });
        }
        let stripped: String = raw.chars().filter(|c| !c.is_whitespace()).collect();
        if stripped.is_empty() || stripped.starts_with('#') || stripped.starts_with(';') {
            continue;
        }
        if let Some(rest) = stripped.strip_prefix('[') {
            let Some(name) = rest.strip_suffix(']') else {
                return Err(CfgError::Syntax {
                    line,
                    message: format!("section header `{stripped}` has no closing `]`"),
                });
            };
            if name.is_empty() {
                return Err(CfgError::Syntax {
                    line,
                    message: "empty section name `[]`".into(),
                });
            }
            sections.push(CfgSection {
                name: name.to_ascii_lowercase(),
                line,
                options: Vec::new(),
            });
            continue;
        }
        let content = match stripped.split_once('#') {
            Some((before, _)) => before,
            None => stripped.as_str(),
        };
        let Some((key, value)) = content.split_once('=') else {
            return Err(CfgError::Syntax {
                line,
                message: format!("expected `key=value` or `[section]`, found `{stripped}`"),
            });
        };
        if key.is_empty() {
            return Err(CfgError::Syntax {
                line,
                message: format!("option `{stripped}` has no key"),
            });
        }
        let Some(section) = sections.last_mut() else {
            return Err(CfgError::Syntax {
                line,
                message: format!("option `{key}` appears before the first [section]"),
            });
        };
        section.options.push(CfgOption {
            key: key.to_string(),
            value: value.to_string(),
            line,
        });
    }
    if sections.is_empty() {
        return Err(CfgError::Empty);
    }
    Ok(sections)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sections_options_and_line_numbers() {
        let text = "# comment\n[net]\nwidth = 416\n; other comment\n\n[convolutional]\nfilters=32 # inline\nactivation=leaky\n";
        let s = parse_cfg(text).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].name, "net");
        assert_eq!(s[0].line, 2);
        assert_eq!(s[0].find("width").unwrap().value, "416");
        assert_eq!(s[0].find("width").unwrap().line, 3);
        assert_eq!(s[1].find("filters").unwrap().value, "32");
        assert_eq!(s[1].find("activation").unwrap().line, 8);
    }

    #[test]
    fn whitespace_is_removed_everywhere_like_darknet_strip() {
        let s = parse_cfg("[route]\nlayers = -1, -2\n").unwrap();
        assert_eq!(s[0].find("layers").unwrap().value, "-1,-2");
    }

    #[test]
    fn first_of_duplicate_keys_wins() {
        let s = parse_cfg("[net]\nwidth=1\nwidth=2\n").unwrap();
        assert_eq!(s[0].find("width").unwrap().value, "1");
        assert_eq!(s[0].duplicate_keys().len(), 1);
        assert_eq!(s[0].duplicate_keys()[0].line, 3);
    }

    #[test]
    fn errors_name_the_line() {
        assert_eq!(
            parse_cfg("[net]\nwidth\n"),
            Err(CfgError::Syntax {
                line: 2,
                message: "expected `key=value` or `[section]`, found `width`".into()
            })
        );
        assert!(matches!(
            parse_cfg("width=3\n"),
            Err(CfgError::Syntax { line: 1, .. })
        ));
        assert!(matches!(
            parse_cfg("[net\n"),
            Err(CfgError::Syntax { line: 1, .. })
        ));
        assert!(matches!(
            parse_cfg("[net]\n=3\n"),
            Err(CfgError::Syntax { line: 2, .. })
        ));
        assert_eq!(parse_cfg("# nothing\n\n"), Err(CfgError::Empty));
    }

    #[test]
    fn binary_garbage_is_rejected() {
        assert_eq!(
            parse_cfg_bytes(b"[net]\nwidth=1\n\x00\x01"),
            Err(CfgError::Binary { line: 3 })
        );
        assert_eq!(
            parse_cfg_bytes(b"[net]\n\xff\xfe"),
            Err(CfgError::Binary { line: 2 })
        );
    }
}
