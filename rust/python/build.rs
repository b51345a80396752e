//! Issue 14, one source per fact: the docstrings of the Python module live in
//! `python/offsetquad/_core.pyi` only. This script reads the stub and writes
//! `$OUT_DIR/pydoc.rs`, a macro `pydoc!(Class.name)` / `pydoc!(function)` that expands to the
//! docstring of that module-level function, class, method or property as
//! `ast.get_docstring` gives it (the text of `inspect.cleandoc`). The binding writes
//! `#[doc = pydoc!(Gains.kx)]` where it used to repeat the text in `///` comments; a key the
//! stub lacks is a compile error naming it, a docstring this parser cannot read fails here.
//!
//! The parser knows the stub's regular shape: `class X...:` / `def f(...)...:` headers (over
//! several lines when brackets are open), decorators, and a triple-quoted docstring as the
//! first statement (plain or `r` prefixed; `\` escapes decoded as Python does).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const STUB: &str = "../../python/offsetquad/_core.pyi";

fn main() {
    println!("cargo:rerun-if-changed={STUB}");
    println!("cargo:rerun-if-changed=build.rs");
    let src = std::fs::read_to_string(STUB).unwrap_or_else(|e| panic!("cannot read the stub {STUB}: {e}"));
    let docs = match docstrings(&src) {
        Ok(d) => d,
        Err(e) => panic!("\n\n{STUB}: {e}\n(rust/python/build.rs turns the stub's docstrings into the binding's __doc__)\n"),
    };
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    write_macro(&out.join("pydoc.rs"), &docs);
}

/// (qualified name, cleaned docstring) of every class, function, method and property.
fn docstrings(src: &str) -> Result<Vec<(String, String)>, String> {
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

/// `macro_rules! pydoc` with one arm per key (`Gains.kx` as tokens `Gains . kx`) and a last
/// arm that names a missing key.
fn write_macro(path: &Path, docs: &[(String, String)]) {
    let mut s = String::from("/// The docstring of a Python name, from `_core.pyi` (generated by build.rs).\nmacro_rules! pydoc {\n");
    for (key, doc) in docs {
        let hashes = "#".repeat((0..).find(|&n| !doc.contains(&format!("\"{}", "#".repeat(n)))).unwrap_or(0) + 1);
        let _ = writeln!(s, "    ({}) => {{ r{hashes}\"{doc}\"{hashes} }};", key.replace('.', " . "));
    }
    s.push_str(
        "    ($($key:tt)+) => { compile_error!(concat!(\"no docstring for `\", $(stringify!($key),)+ \"` in python/offsetquad/_core.pyi: add the name and its docstring to the stub (the one source of the module's docstrings, read by rust/python/build.rs)\")) };\n}\n",
    );
    std::fs::write(path, s).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
}
