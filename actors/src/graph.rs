//! A schema's greedy policy as a state-transition graph (the paper's Fig. 6): each state with
//! its greedy action, and the observed probabilities of the states it led to; in DOT, and laid
//! out and drawn as SVG by a graph-layout library (`layout-rs`, Graphviz's layered layout).

use std::collections::BTreeSet;

use cb_services::State;

use crate::memory::Schema;

/// One edge of the greedy policy: from a state, by its greedy action, to a state it led to, with
/// the observed probability.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge<'a> {
    pub from: State,
    pub action: &'a str,
    pub to: State,
    pub probability: f64,
}

/// The greedy policy's edges, in the table's state order.
pub fn policy_edges(schema: &Schema) -> Vec<Edge<'_>> {
    let all: Vec<usize> = (0..schema.actions.len()).collect();
    let mut out = Vec::new();
    for state in schema.table.values.keys() {
        let Some(a) = schema.table.greedy(state, &all) else {
            continue;
        };
        for (next, p) in schema.table.outcomes(state, a) {
            out.push(Edge {
                from: state.clone(),
                action: schema.actions[a].name(),
                to: next,
                probability: p,
            });
        }
    }
    out
}

/// Every state of the graph: the table's, and those its edges reach.
fn states(schema: &Schema, edges: &[Edge<'_>]) -> Vec<State> {
    let mut states: BTreeSet<State> = schema.table.values.keys().cloned().collect();
    states.extend(edges.iter().map(|e| e.to.clone()));
    states.into_iter().collect()
}

fn is_goal(schema: &Schema, s: &State) -> bool {
    schema.goals.iter().any(|g| g.matches(s))
}

/// DOT's quoted string: backslashes and quotes escaped.
fn quoted(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// The greedy policy in DOT: goal states double-circled, each edge labelled with the action and
/// its probability.
pub fn policy_dot(schema: &Schema) -> String {
    let edges = policy_edges(schema);
    let mut out = format!("digraph {} {{\n  rankdir=LR;\n", quoted(&schema.name));
    for state in states(schema, &edges) {
        let shape = if is_goal(schema, &state) {
            "doublecircle"
        } else {
            "circle"
        };
        out.push_str(&format!(
            "  {} [shape={shape}];\n",
            quoted(&state.to_string())
        ));
    }
    for e in &edges {
        out.push_str(&format!(
            "  {} -> {} [label={}];\n",
            quoted(&e.from.to_string()),
            quoted(&e.to.to_string()),
            quoted(&format!("{} {:.2}", e.action, e.probability))
        ));
    }
    out.push_str("}\n");
    out
}

/// The same graph laid out (layered, left to right, edge crossings reduced) and drawn as SVG.
pub fn policy_svg(schema: &Schema) -> Result<String, String> {
    use layout::backends::svg::SVGWriter;
    use layout::gv::{DotParser, GraphBuilder};
    let dot = policy_dot(schema);
    let tree = DotParser::new(&dot).process()?;
    let mut builder = GraphBuilder::new();
    builder.visit_graph(&tree);
    let mut graph = builder.get();
    if graph.num_nodes() == 0 {
        // Nothing learned yet: an empty drawing rather than the layout's empty-graph panic.
        return Ok(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"200\" height=\"40\">\
             <text x=\"10\" y=\"25\">no states yet</text></svg>\n"
                .into(),
        );
    }
    let mut svg = SVGWriter::new();
    graph.do_it(false, false, false, &mut svg);
    Ok(svg.finalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    use crate::memory::{Action, Provenance, SCHEMA_VERSION};
    use cb_services::learn::{LearnConfig, Table};

    fn state(s: &str) -> State {
        s.parse().unwrap()
    }

    /// A schema that learned `-` -> `0` by `look`, then `0` -> `1` by `grab`.
    fn learned() -> Schema {
        let mut table = Table::new(2);
        table.values.insert(state("-"), vec![0.8, 0.1]);
        table.values.insert(state("0"), vec![0.2, 0.9]);
        let counts =
            |a: usize, next: &str| BTreeMap::from([(a, BTreeMap::from([(state(next), 5u64)]))]);
        table.transitions.insert(state("-"), counts(0, "0"));
        table.transitions.insert(state("0"), counts(1, "1"));
        Schema {
            version: SCHEMA_VERSION,
            name: "toy \"schema\"".into(),
            state: Vec::new(),
            actions: vec![
                Action::Schema {
                    name: "look".into(),
                },
                Action::Schema {
                    name: "grab".into(),
                },
            ],
            goals: vec!["1".parse().unwrap()],
            references: Vec::new(),
            convergence: Default::default(),
            table,
            placement: None,
            provenance: Provenance {
                robot: "r".into(),
                seed: 0,
                episodes: 5,
                config: LearnConfig::default(),
                transferred_from: None,
            },
        }
    }

    #[test]
    fn the_graph_shows_greedy_actions_probabilities_and_goals() {
        let schema = learned();
        let dot = policy_dot(&schema);
        assert!(dot.starts_with("digraph \"toy \\\"schema\\\"\" {"), "{dot}");
        assert!(dot.contains("\"1\" [shape=doublecircle];"), "{dot}");
        assert!(dot.contains("\"-\" [shape=circle];"), "{dot}");
        assert!(
            dot.contains("\"-\" -> \"0\" [label=\"look 1.00\"];"),
            "{dot}"
        );
        assert!(
            dot.contains("\"0\" -> \"1\" [label=\"grab 1.00\"];"),
            "{dot}"
        );
        let svg = policy_svg(&schema).unwrap();
        assert!(svg.contains("<svg"), "{svg}");
        assert!(
            svg.contains("look 1.00") && svg.contains("grab 1.00"),
            "{svg}"
        );
    }

    #[test]
    fn a_schema_that_learned_nothing_draws_an_empty_graph() {
        let mut schema = learned();
        schema.table = cb_services::learn::Table::new(2);
        assert_eq!(policy_edges(&schema), Vec::new());
        assert!(policy_svg(&schema).unwrap().contains("no states yet"));
    }
}
