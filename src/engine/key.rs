//! Node keys: blake3 over a canonical encoding of everything that determines a node's output.
//!
//! key = blake3("wavedb-node" ‖ format version ‖ kind ‖ kind version ‖ canonical params ‖
//! per port: mode and the inputs' output digests, in order). Parameters are encoded after
//! validation into the kind's typed struct, so key order, number formatting (`1.0` vs `1.00`,
//! `1` vs `1.0` for a float field) and defaults left implicit do not matter. Floats are hashed by
//! bit pattern with `-0.0` folded to `0.0`; NaN never reaches here (validation rejects it).

use serde_json::Value;

use super::Graph;

/// Version of the key format; bump when the encoding below changes.
pub const KEY_FORMAT: u32 = 1;

/// Feeds a canonical, type-tagged, length-prefixed encoding of `v` into `h`. Object keys are
/// sorted (serde_json's map is ordered by key).
pub fn hash_value(h: &mut blake3::Hasher, v: &Value) {
    match v {
        Value::Null => {
            h.update(b"n");
        }
        Value::Bool(b) => {
            h.update(if *b { b"t" } else { b"f" });
        }
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                h.update(b"i");
                h.update(&i.to_le_bytes());
            } else if let Some(u) = n.as_u64() {
                h.update(b"u");
                h.update(&u.to_le_bytes());
            } else {
                let f = n.as_f64().expect("json numbers are i64, u64 or f64");
                let f = if f == 0.0 { 0.0 } else { f };
                h.update(b"d");
                h.update(&f.to_bits().to_le_bytes());
            }
        }
        Value::String(s) => {
            h.update(b"s");
            h.update(&(s.len() as u64).to_le_bytes());
            h.update(s.as_bytes());
        }
        Value::Array(a) => {
            h.update(b"a");
            h.update(&(a.len() as u64).to_le_bytes());
            for x in a {
                hash_value(h, x);
            }
        }
        Value::Object(m) => {
            h.update(b"o");
            h.update(&(m.len() as u64).to_le_bytes());
            for (k, x) in m {
                h.update(&(k.len() as u64).to_le_bytes());
                h.update(k.as_bytes());
                hash_value(h, x);
            }
        }
    }
}

/// The key of a node.
pub fn node_key(
    kind: &str,
    kind_version: u32,
    params: &Value,
    inputs: &[(u8, Vec<String>)],
) -> String {
    let mut h = blake3::Hasher::new();
    h.update(b"wavedb-node");
    h.update(&KEY_FORMAT.to_le_bytes());
    h.update(&(kind.len() as u64).to_le_bytes());
    h.update(kind.as_bytes());
    h.update(&kind_version.to_le_bytes());
    hash_value(&mut h, params);
    h.update(&(inputs.len() as u64).to_le_bytes());
    for (mode, digests) in inputs {
        h.update(&[*mode]);
        h.update(&(digests.len() as u64).to_le_bytes());
        for d in digests {
            h.update(d.as_bytes());
        }
    }
    h.finalize().to_hex().to_string()
}

/// Every node's recipe: a blake3 hash of the engine version, the key format, the node's kind,
/// kind version and canonical parameters, and its inputs' recipes per port. It names what a
/// node computes without its input *data*, so `submit` can compute it for nodes whose
/// inputs do not exist yet; a task whose binary yields another recipe runs other code or
/// another pipeline. Nodes are in dependency order, so one pass suffices.
pub fn recipes(g: &Graph) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(g.nodes.len());
    for node in &g.nodes {
        let mut h = blake3::Hasher::new();
        h.update(b"wavedb-recipe");
        let engine = env!("CARGO_PKG_VERSION");
        h.update(&(engine.len() as u64).to_le_bytes());
        h.update(engine.as_bytes());
        h.update(&KEY_FORMAT.to_le_bytes());
        let kind = node.kind.name();
        h.update(&(kind.len() as u64).to_le_bytes());
        h.update(kind.as_bytes());
        h.update(&node.kind.version().to_le_bytes());
        hash_value(&mut h, node.params.canonical());
        h.update(&(node.inputs.len() as u64).to_le_bytes());
        for (ups, port) in node.inputs.iter().zip(node.kind.ports()) {
            h.update(&[port.mode.tag()]);
            h.update(&(ups.len() as u64).to_le_bytes());
            for &u in ups {
                h.update(out[u].as_bytes());
            }
        }
        out.push(h.finalize().to_hex().to_string());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use serde_json::json;

    fn key(p: &Value) -> String {
        node_key("k", 1, p, &[(0, vec!["d".into()])])
    }

    #[test]
    fn negative_zero_folds_and_types_differ() {
        assert_eq!(key(&json!({"a": -0.0})), key(&json!({"a": 0.0})));
        assert_ne!(key(&json!({"a": 1.0})), key(&json!({"a": 1})));
        assert_ne!(key(&json!({"a": "1"})), key(&json!({"a": 1})));
        assert_ne!(key(&json!({"a": [1, 2]})), key(&json!({"a": [2, 1]})));
        assert_ne!(
            node_key("k", 1, &json!({}), &[]),
            node_key("k", 2, &json!({}), &[])
        );
        assert_ne!(
            node_key("k", 1, &json!({}), &[(0, vec!["a".into()])]),
            node_key("k", 1, &json!({}), &[(1, vec!["a".into()])])
        );
    }

    proptest! {
        /// Keys are independent of the order in which parameters were written.
        #[test]
        fn key_order_does_not_matter(vals in proptest::collection::btree_map("[a-z]{1,6}", -1e6f64..1e6, 1..8)) {
            let fwd: serde_json::Map<String, Value> = vals.iter().map(|(k, v)| (k.clone(), json!(v))).collect();
            let mut rev = serde_json::Map::new();
            for (k, v) in vals.iter().rev() { rev.insert(k.clone(), json!(v)); }
            prop_assert_eq!(key(&Value::Object(fwd)), key(&Value::Object(rev)));
        }

        /// Any change of any parameter value changes the key.
        #[test]
        fn any_change_changes_the_key(vals in proptest::collection::btree_map("[a-z]{1,6}", -1e6f64..1e6, 1..8), pick in 0usize..8, delta in 1e-9f64..1.0) {
            let m: serde_json::Map<String, Value> = vals.iter().map(|(k, v)| (k.clone(), json!(v))).collect();
            let mut changed = m.clone();
            let k = changed.keys().nth(pick % m.len()).unwrap().clone();
            let old = changed[&k].as_f64().unwrap();
            let new = old + delta * (1.0 + old.abs());
            prop_assume!(new != old);
            changed.insert(k, json!(new));
            prop_assert_ne!(key(&Value::Object(m)), key(&Value::Object(changed)));
        }
    }
}
