//! Redis URLs without leaking the password.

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
    let auth_len = rest.find('/').unwrap_or(rest.len());
    let at = rest[..auth_len].rfind('@')?;
    let colon = rest[..at].find(':')?;
    Some((auth_start + colon + 1, auth_start + at))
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
    fn scrubs_decoded_passwords() {
        let url = "redis://u:p%40ss@h:1/0";
        assert_eq!(
            scrub("auth p@ss failed for p%40ss", url),
            "auth *** failed for ***"
        );
    }
}
