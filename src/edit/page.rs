//! The editor's page, embedded in the binary: one HTML document with its style and script
//! inline, so it loads nothing from anywhere else and every request for it carries the token.

const HTML: &str = include_str!("page/index.html");
const STYLE: &str = include_str!("page/style.css");
const SCRIPTS: [&str; 3] = [
    include_str!("page/editor.js"),
    include_str!("page/view3d.js"),
    include_str!("page/app.js"),
];

/// The page with `nonce` on its style and script (the Content-Security-Policy allows those
/// two and nothing else).
pub fn html(nonce: &str) -> String {
    // The nonce goes in first: the style and scripts are inserted verbatim after it.
    HTML.replace("{{NONCE}}", nonce)
        .replace("{{STYLE}}", STYLE)
        .replace("{{SCRIPT}}", &SCRIPTS.join("\n"))
}

/// The Content-Security-Policy the page is served with.
pub fn csp(nonce: &str) -> String {
    format!(
        "default-src 'none'; script-src 'nonce-{nonce}'; style-src 'nonce-{nonce}'; \
         connect-src 'self'; img-src 'self' data:; base-uri 'none'; form-action 'none'; \
         frame-ancestors 'none'"
    )
}
