//! SwarmEnv on hand-built and seeded scenes.
