//! Paths into a TOML document, for the property tests that mutate scenario and launch files
//! (`team_model/tests/scenario_fuzz.rs`, `deploy/cli/tests/launch_fuzz.rs`).


use toml::{Table, Value};

#[derive(Debug, Clone, PartialEq)]
pub enum Seg {
    Key(String),
    Index(usize),
}

/// Every node of the document (tables, arrays, leaves), as paths from the root.
pub fn all_paths(table: &Table) -> Vec<Vec<Seg>> {
    fn walk(v: &Value, here: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
        out.push(here.clone());
        match v {
            Value::Table(t) => {
                for (k, child) in t {
                    here.push(Seg::Key(k.clone()));
                    walk(child, here, out);
                    here.pop();
                }
            }
            Value::Array(a) => {
                for (i, child) in a.iter().enumerate() {
                    here.push(Seg::Index(i));
                    walk(child, here, out);
                    here.pop();
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    for (k, v) in table {
        walk(v, &mut vec![Seg::Key(k.clone())], &mut out);
    }
    out
}

/// The node at `path`, if there is one.
pub fn get_mut<'a>(table: &'a mut Table, path: &[Seg]) -> Option<&'a mut Value> {
    let (Seg::Key(first), rest) = path.split_first()? else { return None };
    let mut v = table.get_mut(first)?;
    for seg in rest {
        v = match (seg, v) {
            (Seg::Key(k), Value::Table(t)) => t.get_mut(k)?,
            (Seg::Index(i), Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

/// Removes the node at `path` (nothing when there is none).
pub fn remove(table: &mut Table, path: &[Seg]) {
    let Some((last, parent)) = path.split_last() else { return };
    if parent.is_empty() {
        if let Seg::Key(k) = last {
            table.remove(k);
        }
        return;
    }
    match (last, get_mut(table, parent)) {
        (Seg::Key(k), Some(Value::Table(t))) => {
            t.remove(k);
        }
        (Seg::Index(i), Some(Value::Array(a))) if *i < a.len() => {
            a.remove(*i);
        }
        _ => {}
    }
}
