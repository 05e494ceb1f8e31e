//! `kitti-prep serve`'s library side: the object table ([`table`]), the
//! filters, sort and pages a URL's query string asks for ([`query`]), and
//! the page, script and style shipped inside the binary ([`assets`]). The
//! command (`commands::serve`) fills the table from the library's rules and
//! answers HTTP requests with these.

pub mod query;
pub mod table;

/// The web page, its script and its style, compiled into the binary.
pub mod assets {
    /// The one HTML page: the table, the frame view and the summaries are
    /// views of it, chosen by the path.
    pub const INDEX_HTML: &str = include_str!("assets/index.html");
    pub const APP_JS: &str = include_str!("assets/app.js");
    pub const STYLE_CSS: &str = include_str!("assets/style.css");
}
