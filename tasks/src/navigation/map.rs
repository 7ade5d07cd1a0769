//! The waypoint graph of the navigation task (thesis Fig. 5.1), as data.
//!
//! A map file (TOML, under `configs/maps/`) lists named nodes with grid
//! coordinates, directed edges labelled `right`/`down`/`left`/`up` (the
//! thesis's edge weights 1/2/3/4), the door nodes, the start and the goal.
//!
//! A parsed map serialises in its compiled form (dense edge table, door
//! and terminal indices), which is what the coordinator ships to worker
//! processes: decoding it streams into flat vectors, where parsing the
//! TOML text of a large map would build a document tree hundreds of times
//! its size in every worker. Decoding validates exactly as parsing does.

use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};

/// Direction of an edge; the discriminant is the thesis's edge weight − 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Weight 1.
    Right,
    /// Weight 2.
    Down,
    /// Weight 3.
    Left,
    /// Weight 4.
    Up,
}

impl Direction {
    /// All four, in action order (`up`, `down`, `left`, `right`).
    pub const ACTION_ORDER: [Direction; 4] = [Self::Up, Self::Down, Self::Left, Self::Right];

    fn index(self) -> usize {
        self as usize
    }
}

/// A waypoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Node {
    /// Unique name (doors start with `D`).
    pub name: String,
    /// Column, for figures and docs.
    pub x: i32,
    /// Row (down is positive).
    pub y: i32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    start: String,
    goal: String,
    doors: Vec<String>,
    nodes: Vec<Node>,
    edges: Vec<(String, String, Direction)>,
}

/// Why a map was rejected.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// Not valid TOML or not the map schema.
    #[error("{0}")]
    Parse(String),
    /// Valid TOML, but not a usable map.
    #[error("{0}")]
    Invalid(String),
}

/// The nodes of a map, packed: every name in one string (a large map's
/// names would otherwise be one allocation each, in every worker).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PackedNodes")]
pub struct NodeTable {
    names: String,
    /// `names[ends[i - 1]..ends[i]]` is node `i`'s name.
    ends: Vec<u32>,
    x: Vec<i32>,
    y: Vec<i32>,
}

/// [`NodeTable`] as serialised, before its offsets are checked.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PackedNodes {
    names: String,
    ends: Vec<u32>,
    x: Vec<i32>,
    y: Vec<i32>,
}

impl TryFrom<PackedNodes> for NodeTable {
    type Error = MapError;
    fn try_from(p: PackedNodes) -> Result<Self, MapError> {
        let n = p.ends.len();
        let ok = p.x.len() == n
            && p.y.len() == n
            && p.ends.windows(2).all(|w| w[0] <= w[1])
            && p.ends
                .last()
                .map_or(p.names.is_empty(), |&e| e as usize == p.names.len())
            && p.ends.iter().all(|&e| p.names.is_char_boundary(e as usize));
        if !ok {
            return Err(MapError::Invalid(
                "the compiled map's node names are inconsistent".into(),
            ));
        }
        Ok(NodeTable {
            names: p.names,
            ends: p.ends,
            x: p.x,
            y: p.y,
        })
    }
}

impl NodeTable {
    fn pack(nodes: &[Node]) -> Result<Self, MapError> {
        let mut t = NodeTable {
            names: String::new(),
            ends: Vec::with_capacity(nodes.len()),
            x: Vec::with_capacity(nodes.len()),
            y: Vec::with_capacity(nodes.len()),
        };
        for n in nodes {
            t.names.push_str(&n.name);
            let end = u32::try_from(t.names.len())
                .map_err(|_| MapError::Invalid("the map's node names exceed 4 GiB".into()))?;
            t.ends.push(end);
            t.x.push(n.x);
            t.y.push(n.y);
        }
        Ok(t)
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// Node `i`'s name.
    pub fn name(&self, i: usize) -> &str {
        let start = if i == 0 { 0 } else { self.ends[i - 1] as usize };
        &self.names[start..self.ends[i] as usize]
    }

    /// Node `i`'s (column, row).
    pub fn xy(&self, i: usize) -> (i32, i32) {
        (self.x[i], self.y[i])
    }
}

/// The compiled form of a map, as it is serialised.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CompiledMap {
    nodes: NodeTable,
    /// `next[node * 4 + direction]` (edge weight − 1), `u32::MAX`: none.
    next: Vec<u32>,
    /// Door node indices, in door order.
    doors: Vec<u32>,
    start: u32,
    goal: u32,
}

/// A validated waypoint graph with dense node indices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CompiledMap", into = "CompiledMap")]
pub struct NavigationMap {
    nodes: NodeTable,
    /// `next[node * 4 + dir]`: the node reached along `dir`, or `u32::MAX`.
    next: Vec<u32>,
    /// `door_of[node]`: the door index of a door node, or `u8::MAX`.
    door_of: Vec<u8>,
    /// Door node indices, in door order.
    doors: Vec<u32>,
    /// `adjacent_doors[node]`: bit mask of the doors one edge away.
    adjacent_doors: Vec<u32>,
    n_doors: usize,
    start: usize,
    goal: usize,
}

/// At most this many doors (the state holds one bit per door).
pub const MAX_DOORS: usize = 8;
const NONE: u32 = u32::MAX;

impl NavigationMap {
    /// Parses and validates a map file's text.
    pub fn parse(text: &str) -> Result<Self, MapError> {
        let file: MapFile = toml::from_str(text).map_err(|e| MapError::Parse(e.to_string()))?;
        Self::from_file(file)
    }

    fn from_file(f: MapFile) -> Result<Self, MapError> {
        let mut index = HashMap::with_capacity(f.nodes.len());
        for (i, n) in f.nodes.iter().enumerate() {
            if index.insert(n.name.clone(), i).is_some() {
                return Err(MapError::Invalid(format!(
                    "node `{}` is listed twice",
                    n.name
                )));
            }
        }
        let lookup = |name: &str, what: &str| {
            index.get(name).copied().ok_or_else(|| {
                MapError::Invalid(format!("{what} `{name}` is not a node of the map"))
            })
        };
        let start = lookup(&f.start, "start")?;
        let goal = lookup(&f.goal, "goal")?;
        let doors = f
            .doors
            .iter()
            .map(|name| lookup(name, "door").map(|n| n as u32))
            .collect::<Result<Vec<_>, _>>()?;
        let mut next = vec![NONE; f.nodes.len() * 4];
        for (from, to, dir) in &f.edges {
            let (a, b) = (lookup(from, "edge end")?, lookup(to, "edge end")?);
            let slot = &mut next[a * 4 + dir.index()];
            if *slot != NONE {
                return Err(MapError::Invalid(format!(
                    "node `{from}` has two edges going {dir:?}"
                )));
            }
            *slot = b as u32;
        }
        Self::from_compiled(CompiledMap {
            nodes: NodeTable::pack(&f.nodes)?,
            next,
            doors,
            start: start as u32,
            goal: goal as u32,
        })
    }

    /// Validates a compiled map (every index in range, then the same rules
    /// as a parsed one) and derives its lookup tables.
    fn from_compiled(f: CompiledMap) -> Result<Self, MapError> {
        let invalid = |m: String| Err(MapError::Invalid(m));
        let n_nodes = f.nodes.len();
        let in_range = |i: u32| (i as usize) < n_nodes;
        if f.next.len() != n_nodes * 4
            || !f.next.iter().all(|&m| m == NONE || in_range(m))
            || !f.doors.iter().all(|&d| in_range(d))
            || !in_range(f.start)
            || !in_range(f.goal)
        {
            return invalid("the compiled map's indices are inconsistent".into());
        }
        let (start, goal) = (f.start as usize, f.goal as usize);
        if f.doors.is_empty() || f.doors.len() > MAX_DOORS {
            return invalid(format!(
                "a map needs 1 to {MAX_DOORS} doors, this one lists {}",
                f.doors.len()
            ));
        }
        let mut door_of = vec![u8::MAX; n_nodes];
        for (d, &n) in f.doors.iter().enumerate() {
            let name = f.nodes.name(n as usize);
            if n as usize == start || n as usize == goal {
                return invalid(format!("door `{name}` cannot be the start or the goal"));
            }
            if door_of[n as usize] != u8::MAX {
                return invalid(format!("door `{name}` is listed twice"));
            }
            door_of[n as usize] = d as u8;
        }
        let next = f.next;
        let mut adjacent_doors = vec![0u32; n_nodes];
        for (n, adj) in adjacent_doors.iter_mut().enumerate() {
            for dir in 0..4 {
                let m = next[n * 4 + dir];
                if m != NONE && door_of[m as usize] != u8::MAX {
                    *adj |= 1 << door_of[m as usize];
                }
            }
        }
        let map = NavigationMap {
            n_doors: f.doors.len(),
            nodes: f.nodes,
            next,
            door_of,
            doors: f.doors,
            adjacent_doors,
            start,
            goal,
        };
        for (d, &n) in map.doors.iter().enumerate() {
            let n = n as usize;
            let has_in = map.adjacent_doors.iter().any(|m| m & (1 << d) != 0);
            let has_out = (0..4).any(|dir| map.next[n * 4 + dir] != NONE);
            if !has_in || !has_out {
                return invalid(format!(
                    "door `{}` needs neighbours: an edge into it and one out of it",
                    map.nodes.name(n)
                ));
            }
        }
        if map.distance(map.start, map.goal, 0).is_none() {
            return invalid(format!(
                "the goal `{}` cannot be reached from the start `{}` with every door closed",
                map.nodes.name(goal),
                map.nodes.name(start)
            ));
        }
        Ok(map)
    }

    /// Edges on the shortest path from `from` to `to` with the doors in
    /// `open` (a bit mask) passable, or `None` if unreachable.
    pub fn distance(&self, from: usize, to: usize, open: u32) -> Option<usize> {
        let mut dist = vec![usize::MAX; self.nodes.len()];
        let mut queue = VecDeque::from([from]);
        dist[from] = 0;
        while let Some(n) = queue.pop_front() {
            if n == to {
                return Some(dist[n]);
            }
            for dir in 0..4 {
                let m = self.next[n * 4 + dir];
                if m != NONE && self.passable(m as usize, open) && dist[m as usize] == usize::MAX {
                    dist[m as usize] = dist[n] + 1;
                    queue.push_back(m as usize);
                }
            }
        }
        None
    }

    /// Whether node `n` can be entered with the doors in `open`.
    #[inline]
    pub fn passable(&self, n: usize, open: u32) -> bool {
        let d = self.door_of[n];
        d == u8::MAX || open & (1 << d) != 0
    }

    /// The bit of node `n`'s door in a door mask (0 if `n` is no door).
    #[inline]
    pub fn door_bit(&self, n: usize) -> u32 {
        match self.door_of[n] {
            u8::MAX => 0,
            d => 1 << d,
        }
    }

    /// The node one edge along `dir` from `n`, if any.
    #[inline]
    pub fn neighbour(&self, n: usize, dir: Direction) -> Option<usize> {
        let m = self.next[n * 4 + dir.index()];
        (m != NONE).then_some(m as usize)
    }

    /// Bit mask of the doors adjacent to node `n`.
    #[inline]
    pub fn adjacent_doors(&self, n: usize) -> u32 {
        self.adjacent_doors[n]
    }

    /// Dense index of the node called `name`.
    pub fn node_index(&self, name: &str) -> Option<usize> {
        (0..self.nodes.len()).find(|&i| self.nodes.name(i) == name)
    }

    /// The nodes, in file order (dense index = position).
    pub fn nodes(&self) -> &NodeTable {
        &self.nodes
    }
    /// Number of doors.
    pub fn n_doors(&self) -> usize {
        self.n_doors
    }
    /// Start node index.
    pub fn start(&self) -> usize {
        self.start
    }
    /// Goal node index.
    pub fn goal(&self) -> usize {
        self.goal
    }
}

impl TryFrom<CompiledMap> for NavigationMap {
    type Error = MapError;
    fn try_from(f: CompiledMap) -> Result<Self, MapError> {
        Self::from_compiled(f)
    }
}

impl From<NavigationMap> for CompiledMap {
    fn from(m: NavigationMap) -> Self {
        CompiledMap {
            nodes: m.nodes,
            next: m.next,
            doors: m.doors,
            start: m.start as u32,
            goal: m.goal as u32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"
        start = "A"
        goal = "C"
        doors = ["D1"]
        nodes = [{ name = "A", x = 0, y = 0 }, { name = "B", x = 1, y = 0 },
                 { name = "C", x = 2, y = 0 }, { name = "D1", x = 1, y = 1 }]
        edges = [["A", "B", "right"], ["B", "C", "right"], ["B", "D1", "down"], ["D1", "B", "up"]]
    "#;

    #[test]
    fn parses_and_measures() {
        let m = NavigationMap::parse(SMALL).unwrap();
        assert_eq!(m.distance(m.start(), m.goal(), 0), Some(2));
        assert_eq!(m.adjacent_doors(m.node_index("B").unwrap()), 1);
        assert!(!m.passable(m.node_index("D1").unwrap(), 0));
    }

    #[test]
    fn rejects_unreachable_goal() {
        let text = SMALL.replace(r#"["B", "C", "right"],"#, "");
        let err = NavigationMap::parse(&text).unwrap_err().to_string();
        assert!(err.contains("cannot be reached"), "{err}");
    }

    #[test]
    fn rejects_door_without_neighbours() {
        let text = SMALL.replace(r#", ["B", "D1", "down"], ["D1", "B", "up"]"#, "");
        let err = NavigationMap::parse(&text).unwrap_err().to_string();
        assert!(err.contains("needs neighbours"), "{err}");
    }

    #[test]
    fn rejects_unknown_node_and_bad_direction() {
        let err =
            NavigationMap::parse(&SMALL.replace(r#"goal = "C""#, r#"goal = "Z""#)).unwrap_err();
        assert!(err.to_string().contains("`Z`"));
        let err = NavigationMap::parse(&SMALL.replace("\"up\"]", "\"north\"]"));
        assert!(err.is_err());
    }

    #[test]
    fn the_compiled_form_round_trips_and_is_validated() {
        let m = NavigationMap::parse(SMALL).unwrap();
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<NavigationMap>(&json).unwrap(), m);
        // An edge to a node that does not exist, and a door that is the
        // start, are refused as they are in a map file.
        let bad = json.replace("\"start\":0", "\"start\":9");
        let err = serde_json::from_str::<NavigationMap>(&bad).unwrap_err();
        assert!(err.to_string().contains("inconsistent"), "{err}");
        let door = m.node_index("D1").unwrap();
        let bad = json.replace("\"start\":0", &format!("\"start\":{door}"));
        let err = serde_json::from_str::<NavigationMap>(&bad).unwrap_err();
        assert!(err.to_string().contains("cannot be the start"), "{err}");
    }
}
