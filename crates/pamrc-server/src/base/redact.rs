//! What a client may be told of the server's files: no server path in any message
//! (issue 24). The OS's and the libraries' errors name the files they failed on; every
//! message leaving either edge passes [`scrub_paths`] ([`super::error::ApiError::message`]).

use std::path::Path;

/// `path` as a client may see it: from the `recordings` directory on, else its file name;
/// never the server's absolute path.
pub fn shown(path: &Path) -> String {
    let parts: Vec<_> = path.components().collect();
    let from = parts
        .iter()
        .rposition(|c| c.as_os_str() == "recordings")
        .unwrap_or(parts.len().saturating_sub(1));
    parts[from..]
        .iter()
        .map(|c| c.as_os_str().to_string_lossy())
        .collect::<Vec<_>>()
        .join("/")
}

/// `message` with every absolute path in it shown as [`shown`] shows it: the OS's and the
/// libraries' errors name the files they failed on (tempfile adds `at path "/srv/…"`), and
/// a client must never learn the server's own paths.
pub fn scrub_paths(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find('/') {
        let starts_token = rest[..i]
            .chars()
            .next_back()
            .is_none_or(|c| c.is_whitespace() || matches!(c, '"' | '\'' | '(' | '=' | '`'));
        out.push_str(&rest[..i]);
        if !starts_token {
            out.push('/');
            rest = &rest[i + 1..];
            continue;
        }
        let end = rest[i..]
            .find(|c: char| c.is_whitespace() || matches!(c, '"' | '\'' | ')' | '`' | ','))
            .map_or(rest.len(), |n| i + n);
        out.push_str(&shown(Path::new(&rest[i..end])));
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shown_paths_start_at_the_recordings_directory_or_the_file_name() {
        assert_eq!(
            shown(Path::new("/srv/pamrc/data/recordings/s1-5/part-0.parquet")),
            "recordings/s1-5/part-0.parquet"
        );
        assert_eq!(shown(Path::new("/srv/pamrc/data/session-ids")), "session-ids");
    }

    #[test]
    fn absolute_paths_in_messages_are_cut_to_what_a_client_may_see() {
        assert_eq!(
            scrub_paths("No such file or directory (os error 2) at path \"/srv/d/recordings/s1-5/.tmpX\""),
            "No such file or directory (os error 2) at path \"recordings/s1-5/.tmpX\""
        );
        assert_eq!(
            scrub_paths("open /srv/d/state.sqlite3: denied"),
            "open state.sqlite3: denied"
        );
        assert_eq!(scrub_paths("1/2 of a/b, ok"), "1/2 of a/b, ok");
    }
}
