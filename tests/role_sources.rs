//! RALLY's role pipeline (issue 18): the LLM proposes a role in its stage-1 answer, and the
//! configured role source decides what the round flies with: `llm` (the proposal, counted
//! fallback when there is none), `rmix` (the role network on (o_i, g'_i), overriding it) or
//! `rules` (the rank rule). Each source is checked against a second computation of the roles.

use rally::config::Config;
use rally::decision::Role;
use rally::env::SwarmEnv;
use rally::llm::LlmConfig;
use rally::policy::{
    ActionKind, Decision, DecisionContext, PolicyFactory, PolicyKind, RandomRoles, RmixRoles, RoleSelector,
    RoleSource, RuleRoles, load_agent_net, make_pursuer, run_scale,
};
use rally::reason::RulesReasoner;
use rally::runner::{EpisodeObserver, run_episode};

use super::llm::openai;
use super::mock_server::{Behaviour, MockServer, smart_answer};
use crate::support::small_config;

/// A round's decisions and the roles a second selector gives for the same round.
type Round = (Vec<Decision>, Vec<Role>);

/// Every round, checked against a second selector.
struct Check<'a> {
    hops: usize,
    second: Option<&'a mut dyn RoleSelector>,
    rounds: Vec<Round>,
}

impl EpisodeObserver for Check<'_> {
    fn on_decision(&mut self, env: &SwarmEnv, d: &[Decision]) {
        let observations = env.observations();
        let reach: Vec<Vec<usize>> = (0..env.num_agents()).map(|i| env.reachable(i, self.hops)).collect();
        let mut state = Vec::new();
        env.state_vector(&mut state);
        let ctx = DecisionContext {
            step: env.step_index(),
            observations: &observations,
            reach: &reach,
            goal_points: env.goal_points(),
            max_formation: env.config().control.max_group,
            min_formation: env.config().world.targets.min_members,
            half_width: env.config().world.arena.half_width,
            state: &state,
        };
        let intents: Vec<usize> = d.iter().map(|d| d.intent).collect();
        let scores = RuleRoles::new(RulesReasoner::default()).scores(&ctx, &intents);
        let second = self.second.as_mut().map_or_else(Vec::new, |s| s.roles(&ctx, &intents, &scores, 3));
        self.rounds.push((d.to_vec(), second));
    }
}

/// Runs `cfg` with `llm`, checking every round against `second`.
fn rounds(cfg: &Config, llm: &LlmConfig, second: Option<&mut dyn RoleSelector>) -> (u64, Vec<Round>) {
    let factory = PolicyFactory::new(&cfg.policy, llm, &cfg.env()).unwrap();
    let mut policy = factory.make();
    let mut pursuer = make_pursuer(&cfg.pursuer).unwrap();
    let mut check = Check { hops: cfg.comm.hops, second, rounds: Vec::new() };
    let r = run_episode(&cfg.env(), policy.as_mut(), pursuer.as_mut(), cfg.seed, &mut check);
    assert_eq!(r.decisions, 3);
    (r.llm.role_fallbacks, check.rounds)
}

fn rally(source: RoleSource) -> Config {
    let mut cfg = small_config(4, 8, 150, PolicyKind::Rally);
    cfg.policy.roles_from = source;
    cfg
}

fn roles(d: &[Decision]) -> Vec<Role> {
    d.iter().map(|d| d.role).collect()
}

#[test]
fn with_source_llm_the_proposal_is_the_role_flown() {
    // A model that always proposes Coordinator: every role is Coordinator and is recorded as the
    // proposal. The rules rank rule would have made Commanders (checked below).
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let mut rules = RuleRoles::new(RulesReasoner::default());
    let (fallbacks, got) = rounds(&rally(RoleSource::Llm), &openai(&server.url()), Some(&mut rules));
    assert_eq!(fallbacks, 0);
    for (d, rank) in &got {
        assert!(d.iter().all(|d| d.role == Role::Coordinator && d.proposed_role == Some(Role::Coordinator)));
        assert!(rank.contains(&Role::Commander), "the rank rule leads somewhere: {rank:?}");
    }
    // The rules backend proposes by its rank rule, so offline `llm` flies the `rules` roles.
    let mut rules = RuleRoles::new(RulesReasoner::default());
    let (_, got) = rounds(&rally(RoleSource::Llm), &LlmConfig::default(), Some(&mut rules));
    for (d, rank) in &got {
        assert_eq!(&roles(d), rank);
        assert!(d.iter().all(|d| d.proposed_role == Some(d.role)));
    }
}

#[test]
fn with_source_rules_the_rank_rule_overrides_the_proposal() {
    let server = MockServer::start(|_, req| Behaviour::Reply(smart_answer(&req.body)));
    let mut rules = RuleRoles::new(RulesReasoner::default());
    let (_, got) = rounds(&rally(RoleSource::Rules), &openai(&server.url()), Some(&mut rules));
    for (d, rank) in &got {
        assert_eq!(&roles(d), rank);
        assert!(
            d.iter().all(|d| d.proposed_role == Some(Role::Coordinator)),
            "the proposal is still recorded"
        );
    }
}

#[test]
fn with_source_rmix_the_network_picks_from_the_observation_and_intent() {
    let cfg = rally(RoleSource::Rmix);
    let net = load_agent_net(ActionKind::Roles, "", &cfg.env(), 3).unwrap();
    let mut network = RmixRoles::new(net, run_scale(&cfg.env()), RuleRoles::default());
    let (_, got) = rounds(&cfg, &LlmConfig::default(), Some(&mut network));
    for (d, second) in &got {
        assert_eq!(&roles(d), second, "the round's roles are the network's argmax");
    }
}

#[test]
fn with_source_random_the_roles_are_the_episode_seeds_uniform_draws() {
    let cfg = rally(RoleSource::Random);
    // A second stream of the same seed draws the same roles, round after round.
    let mut same = RandomRoles::new(cfg.seed);
    let (_, got) = rounds(&cfg, &LlmConfig::default(), Some(&mut same));
    for (d, second) in &got {
        assert_eq!(&roles(d), second);
    }
    // Another seed's stream does not (8 agents x 3 rounds drawn from 3 roles).
    let mut other = RandomRoles::new(cfg.seed + 1);
    let (_, again) = rounds(&cfg, &LlmConfig::default(), Some(&mut other));
    assert!(again.iter().any(|(d, second)| &roles(d) != second));
    // Uniform over the set: 3,000 draws of 3 roles, each within 5 standard deviations of 1,000.
    let mut counts = [0usize; 3];
    let mut draws = RandomRoles::new(7);
    let set = Role::set(3);
    let observations = vec![rally::env::Observation::default(); 10];
    let reach = vec![Vec::new(); 10];
    let ctx = DecisionContext {
        step: 0,
        observations: &observations,
        reach: &reach,
        goal_points: &[],
        max_formation: 4,
        min_formation: 2,
        half_width: 10.0,
        state: &[],
    };
    for _ in 0..300 {
        for r in draws.roles(&ctx, &[0; 10], &[0.0; 10], 3) {
            counts[set.iter().position(|&s| s == r).unwrap()] += 1;
        }
    }
    let sd = (3000.0_f64 * (1.0 / 3.0) * (2.0 / 3.0)).sqrt();
    assert!(counts.iter().all(|&c| (c as f64 - 1000.0).abs() < 5.0 * sd), "{counts:?}");
}

#[test]
fn a_hostile_role_answer_falls_back_to_the_rank_rule_and_is_counted() {
    // Stage 1 names no role of the set ("Boss"), or none at all: each such agent takes the rank
    // rule's role, one counted role fallback per agent and round; its proposal is `None`.
    for reply in
        ["My role is Boss. My priority is urgency, next target point is {p}", "next target point is {p}"]
    {
        let server = MockServer::start(move |_, req| {
            let good = smart_answer(&req.body);
            if req.body.contains("My role is <role>") {
                let p = &good[good.rfind('[').unwrap()..];
                Behaviour::Reply(reply.replace("{p}", p))
            } else {
                Behaviour::Reply(good)
            }
        });
        let mut rules = RuleRoles::new(RulesReasoner::default());
        let (fallbacks, got) = rounds(&rally(RoleSource::Llm), &openai(&server.url()), Some(&mut rules));
        assert_eq!(fallbacks, 3 * 8, "{reply}");
        for (d, rank) in &got {
            assert_eq!(&roles(d), rank);
            assert!(d.iter().all(|d| d.proposed_role.is_none()));
        }
    }
}

#[test]
fn one_stage_refuses_llm_roles_by_name() {
    let mut cfg = small_config(4, 8, 150, PolicyKind::OneStage);
    cfg.policy.roles_from = RoleSource::Llm;
    let err = cfg.policy.check().unwrap_err();
    assert_eq!(err.key, "roles_from");
}
