//! MQTT basics the station's publisher and `ylgs plant` share: the broker
//! URL (`mqtt://HOST:PORT/PREFIX`, `mqtts://` for TLS with rustls), the
//! credentials (from a file or the environment, never the command line,
//! never logged) and the client options with their last will.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use rumqttc::{LastWill, MqttOptions, QoS, TlsConfiguration, Transport};
use serde::Deserialize;

use super::PlantError;

/// The user name for the broker (with [`ENV_PASSWORD`]).
pub const ENV_USERNAME: &str = "YLGS_MQTT_USERNAME";
/// The password for the broker.
pub const ENV_PASSWORD: &str = "YLGS_MQTT_PASSWORD";
/// A credentials file (TOML with `username` and `password`).
pub const ENV_CREDENTIALS_FILE: &str = "YLGS_MQTT_CREDENTIALS";

/// A broker and a topic prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrokerUrl {
    /// `mqtts://`: TLS.
    pub tls: bool,
    /// Host name or address (IPv6 without brackets).
    pub host: String,
    /// TCP port (default 1883, 8883 with TLS).
    pub port: u16,
    /// The topic prefix, without leading or trailing `/`.
    pub prefix: String,
}

impl BrokerUrl {
    /// Parses `mqtt://HOST[:PORT]/PREFIX`. `wildcards`: the prefix may hold
    /// `+` levels (a subscriber's); a station's may not.
    pub fn parse(url: &str, wildcards: bool) -> Result<Self, PlantError> {
        let bad = |why: &str| PlantError::Url {
            url: redact_url(url),
            message: why.to_owned(),
        };
        let (tls, rest) = if let Some(r) = url.strip_prefix("mqtt://") {
            (false, r)
        } else if let Some(r) = url.strip_prefix("mqtts://") {
            (true, r)
        } else {
            return Err(bad("expected mqtt://HOST:PORT/PREFIX or mqtts://…"));
        };
        let (authority, path) = rest.split_once('/').unwrap_or((rest, ""));
        if authority.contains('@') {
            return Err(bad(&format!(
                "credentials do not belong in the URL (the process list shows it); \
                 set {ENV_USERNAME} and {ENV_PASSWORD}, or a credentials file"
            )));
        }
        let (host, port) =
            split_host_port(authority).ok_or_else(|| bad("expected HOST or HOST:PORT"))?;
        let port = match port {
            None => {
                if tls {
                    8883
                } else {
                    1883
                }
            }
            Some(p) => p
                .parse::<u16>()
                .ok()
                .filter(|p| *p > 0)
                .ok_or_else(|| bad(&format!("port {p:?} is not 1–65535")))?,
        };
        let prefix = path.trim_end_matches('/');
        if prefix.is_empty() {
            return Err(bad("expected a topic prefix after the host, e.g. /ylgs/s1"));
        }
        for level in prefix.split('/') {
            if level.is_empty() {
                return Err(bad("the topic prefix has an empty level"));
            }
            if level.contains('#') || (level.contains('+') && (level != "+" || !wildcards)) {
                return Err(bad(if wildcards {
                    "only whole `+` levels are allowed in the prefix"
                } else {
                    "a station's prefix has no wildcards"
                }));
            }
        }
        Ok(Self {
            tls,
            host: host.to_owned(),
            port,
            prefix: prefix.to_owned(),
        })
    }

    /// The station's level: the prefix's last (`s1` of `ylgs/s1`).
    pub fn station(&self) -> &str {
        self.prefix.rsplit('/').next().unwrap_or(&self.prefix)
    }

    /// A topic under the prefix.
    pub fn topic(&self, leaf: &str) -> String {
        format!("{}/{leaf}", self.prefix)
    }
}

impl std::fmt::Display for BrokerUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let scheme = if self.tls { "mqtts" } else { "mqtt" };
        if self.host.contains(':') {
            write!(
                f,
                "{scheme}://[{}]:{}/{}",
                self.host, self.port, self.prefix
            )
        } else {
            write!(f, "{scheme}://{}:{}/{}", self.host, self.port, self.prefix)
        }
    }
}

/// The URL with any user info cut out, for error messages.
fn redact_url(url: &str) -> String {
    match (url.find("://"), url.find('@')) {
        (Some(s), Some(at)) if at > s => format!("{}://…@{}", &url[..s], &url[at + 1..]),
        _ => url.to_owned(),
    }
}

fn split_host_port(authority: &str) -> Option<(&str, Option<&str>)> {
    if let Some(rest) = authority.strip_prefix('[') {
        let (host, after) = rest.split_once(']')?;
        let port = match after {
            "" => None,
            p => Some(p.strip_prefix(':')?),
        };
        return (!host.is_empty()).then_some((host, port));
    }
    let (host, port) = match authority.split_once(':') {
        Some((h, p)) => (h, Some(p)),
        None => (authority, None),
    };
    (!host.is_empty() && !host.contains(':')).then_some((host, port))
}

/// A user name and password for the broker. Its `Debug` hides the password.
#[derive(Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Credentials {
    /// The user name.
    pub username: String,
    /// The password.
    password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("username", &self.username)
            .field("password", &"…")
            .finish()
    }
}

impl Credentials {
    /// The credentials in force: [`ENV_USERNAME`] and [`ENV_PASSWORD`], else
    /// the file [`ENV_CREDENTIALS_FILE`] names, else `file` (the station
    /// file's `[plant] credentials_file`); none when none of them is set.
    pub fn from_env_or_file(file: Option<&Path>) -> Result<Option<Self>, PlantError> {
        let user = std::env::var(ENV_USERNAME).ok();
        let pass = std::env::var(ENV_PASSWORD).ok();
        match (user, pass) {
            (Some(username), Some(password)) => {
                return Ok(Some(Self { username, password }));
            }
            (Some(_), None) | (None, Some(_)) => {
                return Err(PlantError::Credentials {
                    source_name: "the environment".into(),
                    message: format!("set both {ENV_USERNAME} and {ENV_PASSWORD}, or neither"),
                });
            }
            (None, None) => {}
        }
        let from_env = std::env::var_os(ENV_CREDENTIALS_FILE).map(PathBuf::from);
        match from_env.as_deref().or(file) {
            Some(p) => Self::read(p).map(Some),
            None => Ok(None),
        }
    }

    /// Reads a credentials file: TOML with `username` and `password`.
    pub fn read(path: &Path) -> Result<Self, PlantError> {
        let err = |message: String| PlantError::Credentials {
            source_name: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(crate::util::chain(&e)))?;
        // The parser's message may quote the line: say only where it failed.
        let creds: Self = toml::from_str(&text).map_err(|e| {
            err(match e.span() {
                Some(s) => format!(
                    "expected TOML with `username` and `password` (problem at line {})",
                    1 + text[..s.start.min(text.len())].matches('\n').count()
                ),
                None => "expected TOML with `username` and `password`".into(),
            })
        })?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            if let Ok(m) = std::fs::metadata(path)
                && m.permissions().mode() & 0o077 != 0
            {
                tracing::warn!(
                    "{}: the MQTT credentials file is readable by others (chmod 600 it)",
                    path.display()
                );
            }
        }
        Ok(creds)
    }

    /// The password (for the client options only).
    pub(super) fn password(&self) -> &str {
        &self.password
    }
}

/// What a connection needs besides the URL.
#[derive(Debug, Clone, Default)]
pub struct ConnectOptions {
    /// User name and password, if the broker wants them.
    pub credentials: Option<Credentials>,
    /// PEM certificate authority for `mqtts://`.
    pub ca_file: Option<PathBuf>,
}

/// Keep-alive: a dead broker or station is noticed within 1.5 × this.
pub const KEEP_ALIVE: Duration = Duration::from_secs(5);

/// Client options: a clean session (the station's outbox, not the broker
/// session, carries what is unacknowledged), keep-alive, credentials, TLS
/// and the last will (`will`: topic and retained payload).
pub fn client_options(
    url: &BrokerUrl,
    client_id: &str,
    connect: &ConnectOptions,
    will: Option<(String, Vec<u8>)>,
) -> Result<MqttOptions, PlantError> {
    let mut o = MqttOptions::new(client_id, url.host.clone(), url.port);
    o.set_keep_alive(KEEP_ALIVE)
        .set_clean_session(true)
        .set_max_packet_size(1 << 20, 1 << 20)
        .set_inflight(64);
    if let Some(c) = &connect.credentials {
        o.set_credentials(c.username.clone(), c.password().to_owned());
    }
    if let Some((topic, payload)) = will {
        o.set_last_will(LastWill::new(topic, payload, QoS::AtLeastOnce, true));
    }
    if url.tls {
        o.set_transport(Transport::tls_with_config(tls_config(
            connect.ca_file.as_deref(),
        )?));
    }
    Ok(o)
}

/// rustls with the ring provider and the given certificate authority.
fn tls_config(ca_file: Option<&Path>) -> Result<TlsConfiguration, PlantError> {
    use rustls::pki_types::CertificateDer;
    use rustls::pki_types::pem::PemObject;
    let Some(ca) = ca_file else {
        return Err(PlantError::Tls(
            "mqtts:// needs a certificate authority: `[plant] ca_file` in the station file".into(),
        ));
    };
    let tls_err = |m: String| PlantError::Tls(format!("{}: {m}", ca.display()));
    let mut roots = rustls::RootCertStore::empty();
    let certs = CertificateDer::pem_file_iter(ca).map_err(|e| tls_err(crate::util::chain(&e)))?;
    for cert in certs {
        let cert = cert.map_err(|e| tls_err(crate::util::chain(&e)))?;
        roots
            .add(cert)
            .map_err(|e| tls_err(crate::util::chain(&e)))?;
    }
    if roots.is_empty() {
        return Err(tls_err("no PEM certificate in the file".into()));
    }
    // ring, not aws-lc-rs: no C/CMake build of aws-lc; rustls 0.23.48
    // deprecated it only for lacking post-quantum key exchange.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| tls_err(crate::util::chain(&e)))?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(TlsConfiguration::Rustls(Arc::new(config)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_with_defaults_and_refuse_credentials() {
        let u = BrokerUrl::parse("mqtt://127.0.0.1:1884/ylgs/s1", false).unwrap();
        assert_eq!(
            (u.host.as_str(), u.port, u.prefix.as_str()),
            ("127.0.0.1", 1884, "ylgs/s1")
        );
        assert_eq!(
            (u.station(), u.topic("weld").as_str()),
            ("s1", "ylgs/s1/weld")
        );
        assert_eq!(u.to_string(), "mqtt://127.0.0.1:1884/ylgs/s1");
        let t = BrokerUrl::parse("mqtts://broker.example/ylgs/s2/", false).unwrap();
        assert_eq!((t.tls, t.port, t.prefix.as_str()), (true, 8883, "ylgs/s2"));
        let v6 = BrokerUrl::parse("mqtt://[::1]:1883/a", false).unwrap();
        assert_eq!(
            (v6.host.as_str(), v6.to_string().as_str()),
            ("::1", "mqtt://[::1]:1883/a")
        );
        let e = BrokerUrl::parse("mqtt://alice:secret@host/ylgs/s1", false).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("credentials do not belong") && !m.contains("secret"),
            "{m}"
        );
        for bad in [
            "http://h/x",
            "mqtt://h",
            "mqtt://h:0/x",
            "mqtt://h:99999/x",
            "mqtt://:1883/x",
            "mqtt://h/a//b",
            "mqtt://h/ylgs/#",
            "mqtt://h/ylgs/+",
        ] {
            assert!(BrokerUrl::parse(bad, false).is_err(), "{bad}");
        }
        let sub = BrokerUrl::parse("mqtt://h:1/ylgs/+", true).unwrap();
        assert_eq!(sub.prefix, "ylgs/+");
        assert!(BrokerUrl::parse("mqtt://h:1/ylgs/s+", true).is_err());
    }

    #[test]
    fn credentials_read_from_a_file_and_hide_the_password() {
        let dir = std::env::temp_dir().join(format!("ylgs-creds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("mqtt.toml");
        std::fs::write(&p, "username = \"cell7\"\npassword = \"hunter2\"\n").unwrap();
        let c = Credentials::read(&p).unwrap();
        assert_eq!((c.username.as_str(), c.password()), ("cell7", "hunter2"));
        assert!(!format!("{c:?}").contains("hunter2"));
        std::fs::write(&p, "username = \"cell7\"\npasword = \"hunter2\"\n").unwrap();
        let e = Credentials::read(&p).unwrap_err().to_string();
        assert!(e.contains("mqtt.toml") && !e.contains("hunter2"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn mqtts_needs_a_readable_authority() {
        let u = BrokerUrl::parse("mqtts://h/x", false).unwrap();
        let e = client_options(&u, "id", &ConnectOptions::default(), None).unwrap_err();
        assert!(e.to_string().contains("ca_file"), "{e}");
        let missing = ConnectOptions {
            credentials: None,
            ca_file: Some(PathBuf::from("/nonexistent/ca.pem")),
        };
        let e = client_options(&u, "id", &missing, None).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/ca.pem"), "{e}");
    }
}
