//! The page's files, embedded in the binary (plain ES modules, no build step).

/// The page.
pub const INDEX_HTML: &str = include_str!("../../assets/ui/index.html");

/// The page's other files by name: (content type, body).
const FILES: &[(&str, &str, &str)] = &[
    (
        "style.css",
        "text/css; charset=utf-8",
        include_str!("../../assets/ui/style.css"),
    ),
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_str!("../../assets/ui/app.js"),
    ),
    (
        "net.js",
        "text/javascript; charset=utf-8",
        include_str!("../../assets/ui/net.js"),
    ),
    (
        "view.js",
        "text/javascript; charset=utf-8",
        include_str!("../../assets/ui/view.js"),
    ),
    (
        "overlay.js",
        "text/javascript; charset=utf-8",
        include_str!("../../assets/ui/overlay.js"),
    ),
    (
        "keys.js",
        "text/javascript; charset=utf-8",
        include_str!("../../assets/ui/keys.js"),
    ),
    (
        "test/view_checks.js",
        "text/javascript; charset=utf-8",
        include_str!("../../assets/ui/test/view_checks.js"),
    ),
];

/// A file of the page by name.
pub fn get(name: &str) -> Option<(&'static str, &'static str)> {
    FILES
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|(_, content_type, body)| (*content_type, *body))
}
