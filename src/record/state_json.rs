//! The `/state` message written by hand: it is written every step, so it is the one message
//! whose encoding shows in the evaluation's wall time. The bytes parse to exactly what the
//! derived `Serialize` of [`StateMessage`] gives (a test checks it on recorded episodes): keys in
//! declaration order, positions and velocities rounded to [`KINEMATIC_DECIMALS`] decimals,
//! reward values in their shortest round-trip form.

use crate::math::Real;

use super::messages::{KINEMATIC_DECIMALS, StateMessage, round_kinematic};

/// Appends the decimal digits of `n`.
fn push_uint(out: &mut Vec<u8>, mut n: u64) {
    let mut digits = [0u8; 20];
    let mut k = digits.len();
    loop {
        k -= 1;
        digits[k] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    out.extend_from_slice(&digits[k..]);
}

/// Appends `v` in its shortest round-trip form (as serde_json writes it); `null` if not finite.
fn push_exact(out: &mut Vec<u8>, v: Real) {
    if v.is_finite() {
        out.extend_from_slice(zmij::Buffer::new().format_finite(v).as_bytes());
    } else {
        out.extend_from_slice(b"null");
    }
}

/// 10^KINEMATIC_DECIMALS.
const UNIT: u64 = 10u64.pow(KINEMATIC_DECIMALS);

/// Appends `v` rounded to [`KINEMATIC_DECIMALS`] decimals, without trailing zeros.
fn push_kinematic(out: &mut Vec<u8>, v: Real) {
    let scaled = (v * UNIT as Real).round();
    // Beyond 2^53 the integer path would lose digits; such values never occur in an arena.
    if !scaled.is_finite() || scaled.abs() >= 9.0e15 {
        return push_exact(out, round_kinematic(v));
    }
    let i = scaled as i64;
    if i < 0 {
        out.push(b'-');
    }
    let m = i.unsigned_abs();
    push_uint(out, m / UNIT);
    let mut frac = m % UNIT;
    out.push(b'.');
    if frac == 0 {
        out.push(b'0');
        return;
    }
    let mut digits = [b'0'; KINEMATIC_DECIMALS as usize];
    for d in digits.iter_mut().rev() {
        *d = b'0' + (frac % 10) as u8;
        frac /= 10;
    }
    let len = digits.iter().rposition(|&d| d != b'0').map_or(1, |k| k + 1);
    out.extend_from_slice(&digits[..len]);
}

fn key(out: &mut Vec<u8>, k: &[u8]) {
    out.extend_from_slice(k);
}

/// Appends the JSON of `s` to `out`.
pub fn write_state(out: &mut Vec<u8>, s: &StateMessage) {
    key(out, b"{\"step\":");
    push_uint(out, s.step as u64);
    key(out, b",\"time\":");
    push_exact(out, s.time);
    key(out, b",\"agents\":[");
    for (k, a) in s.agents.iter().enumerate() {
        key(out, if k == 0 { b"{\"x\":" } else { b",{\"x\":" });
        push_kinematic(out, a.x);
        key(out, b",\"y\":");
        push_kinematic(out, a.y);
        key(out, b",\"vx\":");
        push_kinematic(out, a.vx);
        key(out, b",\"vy\":");
        push_kinematic(out, a.vy);
        key(out, b",\"goal\":");
        push_uint(out, a.goal as u64);
        out.push(b'}');
    }
    let p = &s.pursuer;
    key(out, b"],\"pursuer\":{\"x\":");
    push_kinematic(out, p.x);
    key(out, b",\"y\":");
    push_kinematic(out, p.y);
    key(out, b",\"vx\":");
    push_kinematic(out, p.vx);
    key(out, b",\"vy\":");
    push_kinematic(out, p.vy);
    key(out, b"},\"targets\":[");
    for (k, t) in s.targets.iter().enumerate() {
        key(out, if k == 0 { b"{\"goal\":" } else { b",{\"goal\":" });
        push_uint(out, t.goal as u64);
        key(out, b",\"x\":");
        push_exact(out, t.x);
        key(out, b",\"y\":");
        push_exact(out, t.y);
        key(out, b",\"urgency\":");
        push_exact(out, t.urgency);
        out.push(b'}');
    }
    let r = &s.reward;
    key(out, b"],\"reward\":{\"formation\":");
    push_exact(out, r.formation);
    key(out, b",\"navigation\":");
    push_exact(out, r.navigation);
    key(out, b",\"completion\":");
    push_exact(out, r.completion);
    key(out, b",\"enemy\":");
    push_exact(out, r.enemy);
    key(out, b",\"collision\":");
    push_exact(out, r.collision);
    key(out, b",\"total\":");
    push_exact(out, r.total);
    let e = &s.events;
    key(out, b"},\"events\":{\"completed\":");
    push_uint(out, e.completed as u64);
    key(out, b",\"covered\":");
    push_uint(out, e.covered as u64);
    key(out, b",\"collisions\":");
    push_uint(out, e.collisions as u64);
    key(out, b",\"pursuer_contacts\":");
    push_uint(out, e.pursuer_contacts as u64);
    key(out, b"}}");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::messages::{AgentState, BodyState, StepEvents, StepReward, TargetState};

    fn kin(v: f64) -> String {
        let mut out = Vec::new();
        push_kinematic(&mut out, v);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn kinematic_values_are_fixed_point_without_trailing_zeros() {
        assert_eq!(kin(1.234567), "1.23457");
        assert_eq!(kin(-0.000004), "0.0", "rounds to zero without a sign");
        assert_eq!(kin(-0.00004), "-0.00004");
        assert_eq!(kin(2.5), "2.5");
        assert_eq!(kin(-12.0), "-12.0");
        assert_eq!(kin(0.1), "0.1");
        assert_eq!(kin(9.99999999), "10.0");
        assert_eq!(kin(f64::NAN), "null");
        for v in [1.234567, -0.00004, 2.5, 0.1, -7.123456789, 1e13] {
            let parsed: f64 = kin(v).parse().unwrap();
            assert_eq!(parsed, round_kinematic(v), "{v}");
        }
    }

    #[test]
    fn hand_written_json_parses_to_the_serde_json_of_the_same_message() {
        let s = StateMessage {
            step: 12,
            time: 1.2000000000000002,
            agents: vec![
                AgentState { x: 1.0000049, y: -3.3333333, vx: 0.1, vy: -0.00000049, goal: 4 },
                AgentState { x: -9.87654321, y: 0.0, vx: -1.0, vy: 0.25, goal: 0 },
            ],
            pursuer: BodyState { x: 7.5, y: -7.5, vx: 0.333333, vy: 0.0 },
            targets: vec![TargetState { goal: 3, x: -8.0, y: 0.0, urgency: 0.9970000000000001 }],
            reward: StepReward {
                formation: 1.3673073138482008,
                navigation: 0.1 + 0.2,
                completion: -0.0,
                enemy: 0.0,
                collision: 3.424152488735424,
                total: -390.191254435003,
            },
            events: StepEvents { completed: 1, covered: 2, collisions: 3, pursuer_contacts: 4 },
        };
        let mut fast = Vec::new();
        write_state(&mut fast, &s);
        let via_serde = serde_json::to_vec(&s).unwrap();
        let a: serde_json::Value = serde_json::from_slice(&fast).unwrap();
        let b: serde_json::Value = serde_json::from_slice(&via_serde).unwrap();
        assert_eq!(a, b, "\n{}\n{}", String::from_utf8_lossy(&fast), String::from_utf8_lossy(&via_serde));
        let back: StateMessage = serde_json::from_slice(&fast).unwrap();
        assert_eq!(back.reward.total.to_bits(), s.reward.total.to_bits());
        assert_eq!(back.reward.navigation.to_bits(), (0.1f64 + 0.2).to_bits());
    }
}
