//! The Markdown command-line reference rendered from clap definitions, so
//! `docs/cli.md` and `docs/trainer-cli.md` are the `--help` text itself.

/// The Markdown reference of a clap command: `heading` (title and
/// provenance), then the long help of the command and of each subcommand
/// under a `## NAME SUB` heading, wrapped at 100 columns. Shared by the
/// `kitti-prep` and `kitti-train` references.
pub fn render_reference(cmd: clap::Command, heading: &str) -> String {
    let mut cmd = cmd.term_width(100);
    cmd.build();
    let bin = cmd.get_name().to_string();
    let mut out = String::from(heading);
    out.push_str(&format!("## {bin}\n\n```text\n"));
    out.push_str(&cmd.render_long_help().to_string());
    out.push_str("```\n");
    for sub in cmd.get_subcommands_mut() {
        let name = sub.get_name().to_string();
        if name == "help" {
            continue;
        }
        out.push_str(&format!("\n## {bin} {name}\n\n```text\n"));
        out.push_str(&sub.render_long_help().to_string());
        out.push_str("```\n");
    }
    out
}
