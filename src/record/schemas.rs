//! The topics of an episode log and the schema each one carries: `/scene` with Foxglove's own
//! `foxglove.SceneUpdate` protobuf descriptor (taken from the `foxglove` crate, not written
//! here), and our JSON topics with the JSON Schemas in `schemas/*.json`.

use std::borrow::Cow;

use foxglove::Encode;
use foxglove::messages::SceneUpdate;

/// A topic of an episode log.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// `/scene`: `foxglove.SceneUpdate` (protobuf), what Foxglove's 3D panel draws.
    Scene,
    /// `/state`: the swarm after every step, with the step's reward components (JSON).
    State,
    /// `/decision`: every agent's decision at every decision round (JSON).
    Decision,
    /// `/episode`: parameters and scene first, totals last (JSON).
    Episode,
    /// `/sitl/link`: every vehicle's MAVLink figures after each step of a `rally sitl` run
    /// (JSON). Not in [`Topic::ALL`]: its channel is added to a log when first written.
    Link,
}

/// The JSON Schema of `/state`.
pub const STATE_SCHEMA: &str = include_str!("schemas/state.json");
/// The JSON Schema of `/decision`.
pub const DECISION_SCHEMA: &str = include_str!("schemas/decision.json");
/// The JSON Schema of `/episode`.
pub const EPISODE_SCHEMA: &str = include_str!("schemas/episode.json");
/// The JSON Schema of `/sitl/link`.
pub const LINK_SCHEMA: &str = include_str!("schemas/link.json");

impl Topic {
    /// Every topic, in channel order.
    pub const ALL: [Topic; 4] = [Topic::Episode, Topic::Scene, Topic::State, Topic::Decision];

    /// The topic name, e.g. `/scene`.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Scene => "/scene",
            Topic::State => "/state",
            Topic::Decision => "/decision",
            Topic::Episode => "/episode",
            Topic::Link => "/sitl/link",
        }
    }

    /// The topic called `name`, if it is one of ours.
    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The schema name, e.g. `foxglove.SceneUpdate` or `rally.State`.
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::Scene => "foxglove.SceneUpdate",
            Topic::State => "rally.State",
            Topic::Decision => "rally.Decision",
            Topic::Episode => "rally.Episode",
            Topic::Link => "rally.Link",
        }
    }

    /// The schema encoding: `protobuf` for `/scene`, `jsonschema` for the others.
    pub fn schema_encoding(self) -> &'static str {
        match self {
            Topic::Scene => "protobuf",
            _ => "jsonschema",
        }
    }

    /// The message encoding: `protobuf` for `/scene`, `json` for the others.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Topic::Scene => "protobuf",
            _ => "json",
        }
    }

    /// The schema data: a protobuf `FileDescriptorSet` for `/scene`, a JSON Schema otherwise.
    pub fn schema_data(self) -> Cow<'static, [u8]> {
        match self {
            Topic::Scene => scene_schema().data,
            Topic::State => Cow::Borrowed(STATE_SCHEMA.as_bytes()),
            Topic::Decision => Cow::Borrowed(DECISION_SCHEMA.as_bytes()),
            Topic::Episode => Cow::Borrowed(EPISODE_SCHEMA.as_bytes()),
            Topic::Link => Cow::Borrowed(LINK_SCHEMA.as_bytes()),
        }
    }

    /// The schema as the Foxglove SDK describes it (name, encoding, data).
    pub fn foxglove_schema(self) -> foxglove::Schema {
        foxglove::Schema::new(self.schema_name(), self.schema_encoding(), self.schema_data())
    }
}

/// Foxglove's schema of `SceneUpdate`, from the SDK.
fn scene_schema() -> foxglove::Schema {
    // The SDK always has a schema for its well-known types; the fallback keeps the core from
    // failing should that ever change (the tests check the name and encoding).
    SceneUpdate::get_schema()
        .unwrap_or_else(|| foxglove::Schema::new("foxglove.SceneUpdate", "protobuf", &[][..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_schema_is_foxglove_s_own_descriptor() {
        let s = scene_schema();
        assert_eq!(s.name, Topic::Scene.schema_name());
        assert_eq!(s.encoding, "protobuf");
        assert!(s.data.len() > 500, "a FileDescriptorSet, not a placeholder");
    }

    #[test]
    fn json_schemas_parse_and_name_themselves() {
        for t in [Topic::State, Topic::Decision, Topic::Episode] {
            let v: serde_json::Value = serde_json::from_slice(&t.schema_data()).unwrap();
            assert_eq!(v["title"], t.schema_name());
            assert_eq!(v["type"], "object", "Foxglove needs an object at the root");
        }
    }

    #[test]
    fn topic_names_round_trip() {
        for t in Topic::ALL {
            assert_eq!(Topic::from_name(t.name()), Some(t));
        }
        assert_eq!(Topic::from_name("/tf"), None);
    }
}
