//! The docstrings of a Python stub file (issue 14: `python/offsetquad/_core.pyi` is the one
//! source of the extension's docstrings). [`docstrings`] gives every class, function, method
//! and property of a stub with its docstring as Python's `ast.get_docstring` gives it (the text
//! of `inspect.cleandoc`); the extension's build script (`rust/python/build.rs`, which includes
//! this file) turns them into the binding's `#[doc]`s, and `tests/test_stubs.py` checks the
//! result against Python's own parser.
//!
//! The parser knows a stub's regular shape: `class X...:` / `def f(...)...:` headers (over
//! several lines when brackets are open), decorators, and a triple-quoted docstring as the
//! first statement (plain or `r` prefixed; `\` escapes decoded as Python does). Anything else
//! where a docstring could be (another string form, a string that never ends) is an error,
//! never a silently missing docstring. Self-contained (std only): the build script compiles
//! this file on its own.

/// (qualified name such as `Gains.kx`, cleaned docstring) of every class, function, method
/// and property of the stub `src` that has a docstring, in the stub's order; an error names
/// the line it could not read.
pub fn docstrings(src: &str) -> Result<Vec<(String, String)>, String> {
    let lines: Vec<&str> = src.lines().collect();
    let (mut out, mut classes): (Vec<(String, String)>, Vec<(usize, String)>) = (vec![], vec![]);
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        let code = line.trim_start();
        let indent = line.len() - code.len();
        if code.is_empty() || code.starts_with('#') {
            i += 1;
            continue;
        }
        while classes.last().is_some_and(|(ind, _)| *ind >= indent) {
            classes.pop();
        }
        let Some((kind, name)) = header_name(code) else {
            i = skip_statement(&lines, i, code)?;
            continue;
        };
        let end = header_end(&lines, i).map_err(|e| format!("line {}: {e}", i + 1))?;
        let qual: Vec<&str> = classes.iter().map(|(_, n)| n.as_str()).chain([name]).collect();
        let qual = qual.join(".");
        i = end + 1;
        if kind == "class" {
            classes.push((indent, name.to_string()));
        }
        if !lines[end].trim_end().ends_with(':') {
            continue; // `def f(...) -> T: ...`: no docstring
        }
        let Some(k) = (i..lines.len()).find(|&k| !lines[k].trim().is_empty()) else { break };
        if let Some((doc, next)) = literal(&lines, k).map_err(|e| format!("line {} (docstring of {qual}): {e}", k + 1))? {
            if out.iter().any(|(q, _)| *q == qual) {
                return Err(format!("line {}: a second docstring for {qual}", k + 1));
            }
            out.push((qual, cleandoc(&doc)));
            i = next;
        }
    }
    Ok(out)
}

/// The line after the statement at line `i` (`code`, not a header): a triple-quoted string
/// statement (the module's docstring) is skipped whole.
fn skip_statement(lines: &[&str], i: usize, code: &str) -> Result<usize, String> {
    let triple = code.starts_with("\"\"\"") || code.starts_with("r\"\"\"");
    match triple {
        false => Ok(i + 1),
        true => Ok(literal(lines, i).map_err(|e| format!("line {}: {e}", i + 1))?.map_or(i + 1, |(_, next)| next)),
    }
}

/// `("class" | "def", name)` of a header line.
fn header_name(code: &str) -> Option<(&'static str, &str)> {
    let (kind, rest) = [("class", "class "), ("def", "def "), ("def", "async def ")]
        .into_iter()
        .find_map(|(k, p)| code.strip_prefix(p).map(|r| (k, r)))?;
    let n = rest.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(rest.len());
    (n > 0).then(|| (kind, &rest[..n]))
}

/// The last line of the header starting at `start`: where its brackets close.
fn header_end(lines: &[&str], start: usize) -> Result<usize, String> {
    let mut depth = 0i32;
    for (k, line) in lines.iter().enumerate().skip(start) {
        let mut quote = None;
        for c in line.chars() {
            match (quote, c) {
                (Some(q), c) if c == q => quote = None,
                (Some(_), _) => {}
                (None, '"' | '\'') => quote = Some(c),
                (None, '#') => break,
                (None, '(' | '[' | '{') => depth += 1,
                (None, ')' | ']' | '}') => depth -= 1,
                _ => {}
            }
        }
        if depth == 0 {
            return Ok(k);
        }
    }
    Err("a header whose brackets never close".into())
}

/// The triple-quoted string starting at line `k`, if that line starts one: its value and the
/// line after it. Any other string form there is refused (no silent skip of a docstring).
fn literal(lines: &[&str], k: usize) -> Result<Option<(String, usize)>, String> {
    let code = lines[k].trim_start();
    let (raw, body) = match code {
        _ if code.starts_with("\"\"\"") => (false, &code[3..]),
        _ if code.starts_with("r\"\"\"") || code.starts_with("R\"\"\"") => (true, &code[4..]),
        _ if code.starts_with('"') || code.starts_with('\'') || code.starts_with("r'") || code.starts_with("r\"") => {
            return Err("only \"\"\"-quoted docstrings are supported".into())
        }
        _ if code.len() > 2 && code[..3].to_ascii_lowercase().contains('"') => {
            return Err("a string prefix other than r is not supported".into())
        }
        _ => return Ok(None),
    };
    let mut text = String::from(body);
    let mut j = k;
    loop {
        if let Some(end) = closing(&text) {
            let rest = text[end + 3..].trim();
            if !(rest.is_empty() || rest.starts_with('#')) {
                return Err(format!("unexpected {rest:?} after the closing \"\"\""));
            }
            text.truncate(end);
            let value = if raw { text } else { unescape(&text)? };
            return Ok(Some((value, j + 1)));
        }
        j += 1;
        let line = lines.get(j).ok_or("the docstring never ends")?;
        text.push('\n');
        text.push_str(line);
    }
}

/// Byte offset of the closing `"""` in `text`, skipping `\` escapes (a raw string cannot end
/// on an escaped quote either).
fn closing(text: &str) -> Option<usize> {
    let b = text.as_bytes();
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'\\' => i += 2,
            b'"' if b[i..].starts_with(b"\"\"\"") => return Some(i),
            _ => i += 1,
        }
    }
    None
}

/// The character of `\xHH`, `\uHHHH` or `\UHHHHHHHH` (`e` the letter; `it` after it).
fn hex_escape(e: char, it: &mut std::iter::Peekable<std::str::Chars<'_>>) -> Result<char, String> {
    let n = [('x', 2), ('u', 4), ('U', 8)].iter().find(|p| p.0 == e).map_or(0, |p| p.1);
    let hex: String = (0..n).filter_map(|_| it.next()).collect();
    let v = u32::from_str_radix(&hex, 16).ok().filter(|_| hex.len() == n);
    v.and_then(char::from_u32).ok_or(format!("a bad escape \\{e}{hex}"))
}

/// The character of an octal escape `\ooo` (`e` its first digit; `it` after it; 1-3 digits).
fn octal_escape(e: char, it: &mut std::iter::Peekable<std::str::Chars<'_>>) -> Result<char, String> {
    let mut v = e.to_digit(8).unwrap_or(0);
    for _ in 0..2 {
        match it.peek().and_then(|c| c.to_digit(8)) {
            Some(d) => {
                v = v * 8 + d;
                it.next();
            }
            None => break,
        }
    }
    char::from_u32(v).ok_or_else(|| "a bad octal escape".to_string())
}

/// Python's escapes in a non-raw string literal.
fn unescape(s: &str) -> Result<String, String> {
    let mut out = String::new();
    let mut it = s.chars().peekable();
    while let Some(c) = it.next() {
        if c != '\\' {
            out.push(c);
            continue;
        }
        let e = it.next().ok_or("a string ending in a lone backslash")?;
        match e {
            '\n' => {}
            '\\' | '\'' | '"' => out.push(e),
            'n' => out.push('\n'),
            't' => out.push('\t'),
            'r' => out.push('\r'),
            'a' => out.push('\x07'),
            'b' => out.push('\x08'),
            'f' => out.push('\x0c'),
            'v' => out.push('\x0b'),
            'x' | 'u' | 'U' => out.push(hex_escape(e, &mut it)?),
            '0'..='7' => out.push(octal_escape(e, &mut it)?),
            'N' => return Err("\\N{...} escapes are not supported; write the character".into()),
            _ => {
                out.push('\\'); // Python keeps an unknown escape as it is
                out.push(e);
            }
        }
    }
    Ok(out)
}

/// `inspect.cleandoc` (Python 3.11): tabs expanded, the first line's leading blanks and the
/// other lines' common indent removed, blank lines at both ends dropped.
fn cleandoc(doc: &str) -> String {
    let mut lines: Vec<String> = doc.split('\n').map(expandtabs).collect();
    let margin = lines[1..].iter().filter(|l| !l.trim_start().is_empty()).map(|l| l.chars().count() - l.trim_start().chars().count()).min();
    lines[0] = lines[0].trim_start().to_string();
    if let Some(m) = margin {
        for l in &mut lines[1..] {
            *l = l.chars().skip(m).collect();
        }
    }
    while lines.last().is_some_and(|l| l.is_empty()) {
        lines.pop();
    }
    let first = lines.iter().position(|l| !l.is_empty()).unwrap_or(lines.len());
    lines[first..].join("\n")
}

/// `line` with its tabs expanded to the next multiple of 8 columns (`str.expandtabs`).
fn expandtabs(line: &str) -> String {
    let mut out = String::new();
    for c in line.chars() {
        if c == '\t' {
            let n = 8 - out.chars().count() % 8;
            out.extend(std::iter::repeat_n(' ', n));
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stub with every shape the reader knows; the expected docstrings are what Python 3's
    /// `ast.get_docstring` returns for this same text (checked by running it).
    const STUB: &str = r#""""Module docstring, skipped."""

import x

class A:
    """Class A.

        Indented line.
    Last line.
    """

    @property
    def b(self) -> float:
        """The b.\n\tTab \x41\101 \q done."""

    def c(
        self,
        x: int = (1, 2),
    ) -> None: ...

    def d(self, s: str = "(") -> None:
        r"""Raw \n stays, \
        continued."""

    class Inner:
        """Nested."""

def f() -> None:
    """

    Blank lines first.

    """
"#;

    #[test]
    fn reads_names_and_cleaned_docstrings_as_python_does() {
        let want = [
            ("A", "Class A.\n\n    Indented line.\nLast line."),
            ("A.b", "The b.\nTab AA \\q done."),
            ("A.d", "Raw \\n stays, \\\ncontinued."),
            ("A.Inner", "Nested."),
            ("f", "Blank lines first."),
        ];
        let got = docstrings(STUB).unwrap();
        assert_eq!(got, want.map(|(k, d)| (k.to_string(), d.to_string())));
    }

    /// What the reader cannot read is an error naming the line, never a missing docstring.
    #[test]
    fn refuses_what_it_cannot_read() {
        let err = |src: &str| docstrings(src).unwrap_err();
        assert!(err("def f():\n    'single'\n").contains("only \"\"\"-quoted"), "{}", err("def f():\n    'single'\n"));
        assert!(err("def f():\n    b\"\"\"bytes\"\"\"\n").contains("prefix other than r"));
        assert!(err("def f():\n    \"\"\"never\n").contains("never ends"));
        assert!(err("def f(\n").contains("line 1"));
        assert!(err("def f():\n    \"\"\"a\"\"\"\ndef f():\n    \"\"\"b\"\"\"\n").starts_with("line 4: a second docstring for f"));
        assert!(err("def f():\n    \"\"\"bad \\x4\"\"\"\n").contains("bad escape"));
    }
}
