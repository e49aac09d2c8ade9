//! The LLM flags of `rally eval` ([`LlmArgs`]): backend, model, endpoints, cache mode and role
//! count, each a shorthand for one `[llm]` / `[policy]` key, applied as sugar layers after
//! `--set`. The policy itself is chosen with `--policy` (see [`super::LayerArgs`]).

use clap::Args;

use crate::config::Sugar;

/// LLM backend flags.
#[derive(Clone, Debug, Default, Args)]
pub struct LlmArgs {
    /// LLM backend (llm.backend): rules (built in, offline), openai (any OpenAI-compatible
    /// server), replay (recorded decisions), local (a GGUF model run in-process; --model FILE.gguf)
    /// [config default: rules].
    #[arg(long = "llm", value_name = "BACKEND", value_parser = ["rules", "openai", "replay", "local"])]
    pub backend: Option<String>,
    /// Model name sent to the server, or the .gguf file for --llm local (llm.model).
    #[arg(long, value_name = "NAME")]
    pub model: Option<String>,
    /// With --llm local: sample free text instead of masking the logits to the legal answers
    /// (llm.local.constrain = false), to study illegal outputs.
    #[arg(long)]
    pub unconstrained: bool,
    /// Server base URL up to /v1 (llm.endpoints); repeatable: agent i uses endpoint i mod count.
    #[arg(long = "endpoint", value_name = "URL")]
    pub endpoints: Vec<String>,
    /// Response cache (llm.cache): off, read or readwrite [config default: readwrite].
    #[arg(long = "llm-cache", value_name = "MODE", value_parser = ["off", "read", "readwrite"])]
    pub cache: Option<String>,
    /// Number of roles (policy.roles): 1 Executor, 2 + Commander, 3 + Coordinator, 4 + Decoy
    /// [config default: 3].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=4))]
    pub roles: Option<u8>,
    /// Role source of rally / one-stage (policy.roles_from): llm (the stage-1 proposal; rally
    /// only), rmix (the role network), rules or random (uniform, seeded) [config default: rules].
    #[arg(long = "roles-from", value_name = "SOURCE", value_parser = ["llm", "rmix", "rules", "random"])]
    pub roles_from: Option<String>,
    /// RMIX checkpoint (policy.rmix_checkpoint), its .toml beside it [config default: the
    /// shipped models/rmix.safetensors, built in].
    #[arg(long = "rmix-checkpoint", value_name = "PATH")]
    pub rmix_checkpoint: Option<String>,
}

impl LlmArgs {
    /// The sugar layers these flags describe, in flag order.
    pub fn sugar(&self) -> Vec<Sugar> {
        let mut out = Vec::new();
        let mut push = |flag: &str, key: &str, value: toml::Value| {
            out.push(Sugar { flag: flag.to_string(), key: key.to_string(), value });
        };
        if let Some(b) = &self.backend {
            push("--llm", "llm.backend", toml::Value::String(b.clone()));
        }
        if let Some(m) = &self.model {
            push("--model", "llm.model", toml::Value::String(m.clone()));
        }
        if self.unconstrained {
            push("--unconstrained", "llm.local.constrain", toml::Value::Boolean(false));
        }
        if !self.endpoints.is_empty() {
            let list = self.endpoints.iter().map(|e| toml::Value::String(e.clone())).collect();
            push("--endpoint", "llm.endpoints", toml::Value::Array(list));
        }
        if let Some(c) = &self.cache {
            push("--llm-cache", "llm.cache", toml::Value::String(c.clone()));
        }
        if let Some(r) = self.roles {
            push("--roles", "policy.roles", toml::Value::Integer(i64::from(r)));
        }
        if let Some(r) = &self.roles_from {
            push("--roles-from", "policy.roles_from", toml::Value::String(r.clone()));
        }
        if let Some(p) = &self.rmix_checkpoint {
            push("--rmix-checkpoint", "policy.rmix_checkpoint", toml::Value::String(p.clone()));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Probe {
        #[command(flatten)]
        llm: LlmArgs,
    }

    #[test]
    fn flags_become_sugar_layers_for_their_keys() {
        let p = Probe::try_parse_from([
            "x",
            "--llm",
            "openai",
            "--model",
            "smollm2",
            "--endpoint",
            "http://127.0.0.1:8001/v1",
            "--endpoint",
            "http://127.0.0.1:8002/v1",
            "--llm-cache",
            "off",
            "--roles",
            "4",
            "--unconstrained",
        ])
        .unwrap();
        let sugar = p.llm.sugar();
        let keys: Vec<&str> = sugar.iter().map(|s| s.key.as_str()).collect();
        assert_eq!(
            keys,
            ["llm.backend", "llm.model", "llm.local.constrain", "llm.endpoints", "llm.cache", "policy.roles"]
        );
        let toml::Value::Array(list) = &sugar[3].value else { panic!("not a list") };
        assert_eq!(list.len(), 2);
        assert_eq!(sugar[5].value, toml::Value::Integer(4));
        let layers = crate::config::Layers { sugar, ..Default::default() };
        let cfg = crate::config::resolve(&layers).unwrap();
        assert_eq!(cfg.llm.endpoints[1], "http://127.0.0.1:8002/v1");
        assert_eq!(cfg.policy.roles, 4);
        assert!(!cfg.llm.local.constrain);
    }

    #[test]
    fn bad_values_are_usage_errors() {
        assert!(Probe::try_parse_from(["x", "--llm", "gpt"]).is_err());
        assert!(Probe::try_parse_from(["x", "--roles", "5"]).is_err());
        assert!(Probe::try_parse_from(["x", "--llm-cache", "write"]).is_err());
        assert!(Probe::try_parse_from(["x"]).unwrap().llm.sugar().is_empty());
    }
}
