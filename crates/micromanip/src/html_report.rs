//! A small self-contained HTML report: headings, paragraphs, tables, inline SVG plots and
//! images by relative path, for a run folder that can be opened in any browser.
//!
//! Text is escaped; SVG is inlined as given (it is the workflow's own output), minus any XML
//! prolog or doctype, which are not allowed inside HTML.
//!
//! ```
//! use micromanip::html_report::HtmlReport;
//!
//! let html = HtmlReport::new("Run <1>")
//!     .heading("Errors")
//!     .paragraph("mean & max, px")
//!     .table(&["segment", "mean"], &[vec!["A".into(), "0.21".into()]])
//!     .svg("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"10\" height=\"10\"></svg>")
//!     .image("overlay.png", "the last frame")
//!     .to_html();
//! assert!(html.contains("<title>Run &lt;1&gt;</title>"));
//! assert!(html.contains("<td>0.21</td>"));
//! assert!(html.contains("<img src=\"overlay.png\""));
//! ```

use std::fs;
use std::path::Path;

use anyhow::{Context, Result};

/// Styles kept inline so the report is one file besides its images.
const STYLE: &str = "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #bbb;padding:.25em .6em;text-align:right}\
th{background:#eee}td:first-child,th:first-child{text-align:left}figure{margin:1em 0}\
img{max-width:100%;border:1px solid #ccc}.svg svg{max-width:100%;height:auto}";

/// An HTML document built block by block.
#[derive(Clone, Debug, PartialEq)]
pub struct HtmlReport {
    title: String,
    body: String,
}

/// Escapes text for HTML element content and quoted attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// The SVG document without a leading XML declaration or doctype.
fn svg_element(svg: &str) -> &str {
    let mut rest = svg.trim_start();
    loop {
        if rest.starts_with("<?") {
            match rest.find("?>") {
                Some(end) => rest = rest[end + 2..].trim_start(),
                None => return rest,
            }
        } else if rest.starts_with("<!DOCTYPE") || rest.starts_with("<!doctype") {
            match rest.find('>') {
                Some(end) => rest = rest[end + 1..].trim_start(),
                None => return rest,
            }
        } else {
            return rest;
        }
    }
}

impl HtmlReport {
    /// An empty report; the title is also the first heading.
    pub fn new(title: &str) -> Self {
        Self {
            title: title.to_owned(),
            body: format!("<h1>{}</h1>\n", escape(title)),
        }
    }

    /// A section heading.
    pub fn heading(mut self, text: &str) -> Self {
        self.body.push_str(&format!("<h2>{}</h2>\n", escape(text)));
        self
    }

    /// A paragraph of text.
    pub fn paragraph(mut self, text: &str) -> Self {
        self.body.push_str(&format!("<p>{}</p>\n", escape(text)));
        self
    }

    /// A table: one header row, then `rows` (short rows are padded with empty cells).
    pub fn table<S: AsRef<str>>(mut self, headers: &[S], rows: &[Vec<String>]) -> Self {
        self.body.push_str("<table>\n<tr>");
        for h in headers {
            self.body.push_str(&format!("<th>{}</th>", escape(h.as_ref())));
        }
        self.body.push_str("</tr>\n");
        for row in rows {
            self.body.push_str("<tr>");
            for i in 0..headers.len().max(row.len()) {
                let cell = row.get(i).map_or("", String::as_str);
                self.body.push_str(&format!("<td>{}</td>", escape(cell)));
            }
            self.body.push_str("</tr>\n");
        }
        self.body.push_str("</table>\n");
        self
    }

    /// An SVG plot, inlined.
    pub fn svg(mut self, svg: &str) -> Self {
        self.body.push_str("<figure class=\"svg\">\n");
        self.body.push_str(svg_element(svg));
        self.body.push_str("\n</figure>\n");
        self
    }

    /// An image referenced by a path relative to the report (e.g. `overlay.png`).
    pub fn image(mut self, rel_path: &str, alt: &str) -> Self {
        self.body.push_str(&format!(
            "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>\n",
            escape(rel_path),
            escape(alt),
            escape(alt)
        ));
        self
    }

    /// The whole document.
    pub fn to_html(&self) -> String {
        format!(
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n\
             <style>{STYLE}</style>\n</head>\n<body>\n{}</body>\n</html>\n",
            escape(&self.title),
            self.body
        )
    }

    /// Writes the document to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        fs::write(path, self.to_html()).with_context(|| format!("cannot write {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_text_and_attributes() {
        let html = HtmlReport::new("a & b")
            .paragraph("<script>alert('x')</script>")
            .table(&["k"], &[vec!["\"v\"".into(), "extra".into()]])
            .image("dir/over \"lay\".png", "<alt>")
            .to_html();
        assert!(html.contains("<title>a &amp; b</title>"));
        assert!(html.contains("&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;"));
        assert!(!html.contains("<script>"));
        assert!(html.contains("<td>&quot;v&quot;</td><td>extra</td>"));
        assert!(html.contains("src=\"dir/over &quot;lay&quot;.png\" alt=\"&lt;alt&gt;\""));
    }

    #[test]
    fn inlines_svg_without_its_prolog() {
        let html = HtmlReport::new("t")
            .svg("<?xml version=\"1.0\"?>\n<!DOCTYPE svg>\n<svg><rect/></svg>")
            .to_html();
        assert!(html.contains("<figure class=\"svg\">\n<svg><rect/></svg>"));
        assert!(!html.contains("<?xml"));
    }
}
