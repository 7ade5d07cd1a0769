use capfarm_method::pretrain::pretrain_all;
use capfarm_method::qlearning::argmax;
use capfarm_tasks::{Env, TaskDef};
use capfarm_tasks::navigation::NavigationParams;
fn main() {
    let base: toml::Table = std::fs::read_to_string("configs/base/navigation.toml").unwrap().parse().unwrap();
    let mut t = base["task"].as_table().unwrap().clone();
    t.remove("name");
    let params: NavigationParams = toml::Value::Table(t).try_into().unwrap();
    let task = TaskDef::Navigation { params, map_text: std::fs::read_to_string("configs/maps/navigation.toml").unwrap() };
    {
        let mut env = task.navigation().unwrap();
        env.set_capabilities(1);
        let mut s = env.reset(Some(5));
        let plan = [7,7,7,5,6,6,6,5,7,7,7];
        let mut tot = 0.0;
        for a in plan { let st = env.step(a); tot += st.reward; println!("a {a} node {} obs {} r {} term {}", env.node(), st.obs, st.reward, st.terminated); s = st.obs; }
        println!("hand path return {tot} {s}");
        let mut sum = 0.0; let mut fars = 0;
        for ep in 0..10000 { env.reset(None); for a in plan { let st = env.step(a); sum += st.reward; if st.reward < -10.0 { fars += 1; } if st.terminated { break; } } let _ = ep; }
        println!("hand path mean {} fars/ep {}", sum / 10000.0, fars as f64 / 10000.0);
    }
    {
        let mut env = task.navigation().unwrap();
        env.set_capabilities(1);
        env.reset(Some(9));
        for a in [5usize, 1] {
            let mut sum = 0.0; let mut next = std::collections::BTreeMap::new();
            for _ in 0..100000 { env.place(6, 0, 0); let st = env.step(a); sum += st.reward; *next.entry(st.obs).or_insert(0) += 1; }
            println!("from node 6 action {a}: mean r {} next {:?}", sum / 100000.0, next);
        }
    }
    let eps: u64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(800000);
    let p = capfarm_method::PretrainParams { episodes: eps, alpha: 0.1, gamma: 0.95, epsilon_start: 1.0, epsilon_end: 0.05 };
    let (q, _) = pretrain_all(|| task.navigation().unwrap(), &p, 7);
    let mut env = task.navigation().unwrap();
    let len = env.n_states() * env.n_actions();
    for k in 0..5 {
        let qk = &q[k * len..(k + 1) * len];
        let mut line = format!("policy {k}:");
        for h in 0..4u32 {
            env.set_capabilities(h);
            let mut tot = 0.0; let mut steps = 0;
            for ep in 0..2000 {
                let mut s = env.reset(if ep == 0 { Some(1) } else { None });
                loop { let a = argmax(&qk[s*9..s*9+9]); let st = env.step(a); tot += st.reward; steps += 1; s = st.obs; if st.terminated || st.truncated { break; } }
            }
            line += &format!("  human {h:02b}: ret {:.1} steps {:.1}", tot / 2000.0, steps as f64 / 2000.0);
        }
        println!("{line}");
        if k == 1 { env.set_capabilities(1); env.reset(Some(4)); for a in [3usize, 7] { let mut b = 0.0; for _ in 0..20000 { let s0 = env.place(0, 0, 0); let _ = s0; let st = env.step(a); let m = qk[st.obs*9..st.obs*9+9].iter().cloned().fold(f32::MIN, f32::max); b += st.reward + 0.95 * m; } println!("   backup Q(0,{a}) = {} learned {}", b / 20000.0, qk[a]); } }
        for node in [0usize, 2, 4, 6, 8] { let st = (node*3) << 2; println!("   Q[node {node} close closed] = {:?}", &qk[st*9..st*9+9].iter().map(|v| (v*10.0).round()/10.0).collect::<Vec<_>>()); }
        // greedy action trace with own human
        if k < 4 {
            env.set_capabilities(k as u32);
            let mut s = env.reset(Some(3)); let mut tr = String::new();
            for _ in 0..30 { let a = argmax(&qk[s*9..s*9+9]); tr += &format!("{}@{}/{} ", capfarm_tasks::navigation::ACTION_NAMES[a], env.node(), (s >> 2) % 3); let st = env.step(a); s = st.obs; if st.terminated || st.truncated { break; } }
            println!("   trace: {tr}");
        }
    }
}
