//! Redis URLs without leaking the password.

/// Checks that `url` parses as a Redis URL, without connecting; the error
/// is one line naming the URL (password redacted) and the valid form.
pub fn check(url: &str) -> Result<(), String> {
    redis::Client::open(url).map(|_| ()).map_err(|e| {
        format!(
            "`{}` is not a Redis URL ({e}); expected redis://[user:password@]host:port/db",
            redact(url)
        )
    })
}

/// The URL with its password (if any) replaced by `***`.
pub fn redact(url: &str) -> String {
    match password_span(url) {
        Some((start, end)) => format!("{}***{}", &url[..start], &url[end..]),
        None => url.to_string(),
    }
}

/// The password exactly as written in the URL, if there is one.
pub fn password(url: &str) -> Option<&str> {
    password_span(url)
        .map(|(s, e)| &url[s..e])
        .filter(|p| !p.is_empty())
}

/// Byte range of the password in `scheme://user:password@host…`.
fn password_span(url: &str) -> Option<(usize, usize)> {
    let auth_start = url.find("://")? + 3;
    let rest = &url[auth_start..];
    // The user information ends at the last `@`: a password may hold `/`,
    // `?`, `#` or `@` (docs/reliability.md); a host, port and database never
    // hold `@`.
    let at = rest.rfind('@')?;
    let colon = rest[..at].find(':')?;
    Some((auth_start + colon + 1, auth_start + at))
}

/// The URL without its password (`redis://user@host…`), and the password:
/// what may travel through shared memory and what must not.
pub fn split_password(url: &str) -> (String, Option<String>) {
    match password_span(url) {
        Some((s, e)) if e > s => (
            format!("{}{}", &url[..s - 1], &url[e..]),
            Some(url[s..e].to_string()),
        ),
        _ => (url.to_string(), None),
    }
}

/// Puts `password` back into a URL from [`split_password`].
pub fn with_password(url: &str, password: &str) -> String {
    let Some(auth_start) = url.find("://").map(|i| i + 3) else {
        return url.to_string();
    };
    let rest = &url[auth_start..];
    match rest.rfind('@') {
        Some(at) => format!(
            "{}:{password}{}",
            &url[..auth_start + at],
            &url[auth_start + at..]
        ),
        None => format!("{}:{password}@{rest}", &url[..auth_start]),
    }
}

/// `msg` with every appearance of the URL's password (raw and
/// percent-decoded) replaced by `***`.
pub fn scrub(msg: &str, url: &str) -> String {
    let mut out = msg.to_string();
    if let Some(p) = password(url) {
        out = out.replace(p, "***");
        let decoded = percent_decode(p);
        if !decoded.is_empty() {
            out = out.replace(&decoded, "***");
        }
    }
    out
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let Some(v) = std::str::from_utf8(&b[i + 1..i + 3])
                .ok()
                .and_then(|h| u8::from_str_radix(h, 16).ok())
            {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn redacts_only_the_password() {
        assert_eq!(
            redact("redis://bob:hunter2@127.0.0.1:6379/0"),
            "redis://bob:***@127.0.0.1:6379/0"
        );
        assert_eq!(
            redact("redis://127.0.0.1:6379/0"),
            "redis://127.0.0.1:6379/0"
        );
        assert_eq!(redact("redis://bob@h:1/0"), "redis://bob@h:1/0");
        assert_eq!(redact("redis://:p%40ss@h:1/2"), "redis://:***@h:1/2");
    }

    #[test]
    fn passwords_with_slashes_are_redacted_and_split() {
        let url = "redis://bob:se/cr@t/x@127.0.0.1:6379/0";
        assert_eq!(redact(url), "redis://bob:***@127.0.0.1:6379/0");
        let (bare, pw) = split_password(url);
        assert_eq!(bare, "redis://bob@127.0.0.1:6379/0");
        assert_eq!(pw.as_deref(), Some("se/cr@t/x"));
        assert_eq!(with_password(&bare, "se/cr@t/x"), url);
        let (bare, pw) = split_password("redis://:p/w@h:1/2");
        assert_eq!(
            (bare.as_str(), pw.as_deref()),
            ("redis://@h:1/2", Some("p/w"))
        );
        assert_eq!(with_password(&bare, "p/w"), "redis://:p/w@h:1/2");
        assert_eq!(split_password("redis://h:1/0").1, None);
    }

    #[test]
    fn scrubs_decoded_passwords() {
        let url = "redis://u:p%40ss@h:1/0";
        assert_eq!(
            scrub("auth p@ss failed for p%40ss", url),
            "auth *** failed for ***"
        );
    }
}
