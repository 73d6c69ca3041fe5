//! XML documents of user input (URDFs, module files), read with a bound on
//! their nesting: the parser recurses once per nested element, so a
//! document nested deeper than any robot would exhaust its stack.

use crate::error::{Error, Result};

/// Most elements nested in one another that a document may have: a URDF
/// nests 4–5 deep (robot, link, visual, geometry, mesh), a module file one
/// more; 256 leaves room for any extension and is far below what the
/// parser's recursion can take on a thread's stack.
pub const MAX_DEPTH: usize = 256;

/// The document of `xml` (read from `file`), once its nesting is checked.
pub(crate) fn document<'a>(xml: &'a str, file: &str) -> Result<roxmltree::Document<'a>> {
    check_depth(xml, file)?;
    roxmltree::Document::parse(xml).map_err(|e| Error::Xml {
        file: file.to_string(),
        line: e.pos().row,
        column: e.pos().col,
        message: e.to_string(),
    })
}

/// Fails, naming the line and column of the element that goes deeper than
/// [`MAX_DEPTH`], without recursing: a scan of the tags (comments, CDATA,
/// processing instructions and declarations skipped; quoted attribute
/// values may hold `>`). Malformed XML is left for the parser to name.
fn check_depth(xml: &str, file: &str) -> Result<()> {
    let b = xml.as_bytes();
    // The index just past the first `end` at or after `from` (or the end).
    let past = |from: usize, end: &[u8]| -> usize {
        b[from..]
            .windows(end.len())
            .position(|w| w == end)
            .map_or(b.len(), |k| from + k + end.len())
    };
    let (mut i, mut depth) = (0, 0usize);
    while let Some(k) = b[i..].iter().position(|&c| c == b'<') {
        let at = i + k;
        let rest = &b[at..];
        i = if rest.starts_with(b"<!--") {
            past(at + 4, b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            past(at + 9, b"]]>")
        } else if rest.starts_with(b"<?") {
            past(at + 2, b"?>")
        } else if rest.starts_with(b"<!") || rest.starts_with(b"</") {
            if rest.starts_with(b"</") {
                depth = depth.saturating_sub(1);
            }
            past(at + 2, b">")
        } else {
            // A start tag: to its `>`, outside quoted values.
            let mut j = at + 1;
            let mut quote = None;
            while j < b.len() {
                match (b[j], quote) {
                    (q @ (b'"' | b'\''), None) => quote = Some(q),
                    (c, Some(q)) if c == q => quote = None,
                    (b'>', None) => break,
                    _ => {}
                }
                j += 1;
            }
            if j >= b.len() || b[j - 1] != b'/' {
                depth += 1;
            }
            if depth > MAX_DEPTH {
                let line = b[..at].iter().filter(|&&c| c == b'\n').count() as u32 + 1;
                let column = (at
                    - b[..at]
                        .iter()
                        .rposition(|&c| c == b'\n')
                        .map_or(0, |n| n + 1)) as u32
                    + 1;
                return Err(Error::Xml {
                    file: file.to_string(),
                    line,
                    column,
                    message: format!(
                        "elements nested more than {MAX_DEPTH} deep (no robot description nests so deep)"
                    ),
                });
            }
            j + 1
        };
        if i >= b.len() {
            break;
        }
    }
    Ok(())
}

/// The text of the regular file at `path`. Anything else (a FIFO, a device,
/// a folder) is refused before it is opened: reading a FIFO would block until
/// someone writes it.
pub fn read_text(path: &std::path::Path) -> std::io::Result<String> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    std::fs::read_to_string(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nested(n: usize, close: bool) -> String {
        let mut s = String::from("<robot name=\"r\">\n<link name=\"a\">");
        s.push_str(&"<x a='>'>".repeat(n));
        if close {
            s.push_str(&"</x>".repeat(n));
            s.push_str("</link></robot>");
        }
        s
    }

    #[test]
    fn nesting_past_the_bound_is_an_error_naming_where() {
        for close in [true, false] {
            let e = check_depth(&nested(20_000, close), "deep.urdf").unwrap_err();
            let Error::Xml { line, column, .. } = &e else {
                panic!("{e}")
            };
            // robot and link, then the 255th <x> goes past 256.
            assert_eq!((*line, *column), (2, 16 + 9 * 254), "{e}");
            assert!(e.to_string().contains("nested more than 256 deep"), "{e}");
        }
    }

    #[test]
    fn what_does_not_nest_is_not_counted() {
        let ok = nested(MAX_DEPTH - 2, true);
        assert!(check_depth(&ok, "ok").is_ok());
        let flat = format!(
            "<robot>{}<!-- <a><a><a> -->{}<![CDATA[<a><a>]]><?pi <a> ?></robot>",
            "<a/>".repeat(10_000),
            "<b></b>".repeat(10_000)
        );
        assert!(check_depth(&flat, "flat").is_ok());
        assert!(check_depth(&nested(MAX_DEPTH - 1, true), "one more").is_err());
    }
}
