use capfarm_method::qlearning;
use capfarm_tasks::{Env, TaskDef};
use capfarm_tasks::navigation::NavigationParams;
use rand::{Rng, SeedableRng};
fn main() {
    let base: toml::Table = std::fs::read_to_string("configs/base/navigation.toml").unwrap().parse().unwrap();
    let mut t = base["task"].as_table().unwrap().clone();
    t.remove("name");
    let mut params: NavigationParams = toml::Value::Table(t).try_into().unwrap();
    if let Ok(v) = std::env::var("SLOW") { params.human_slow_step_prob = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("SIGMA") { params.distance_noise_sigma = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("FAR") { params.far_above = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("DOOR") { params.door_open_prob = v.parse().unwrap(); }
    let task = TaskDef::Navigation { params, map_text: std::fs::read_to_string("configs/maps/navigation.toml").unwrap() };
    let mut env = task.navigation().unwrap();
    let na = 9; let mut q = vec![0f32; env.n_states()*na];
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
    let episodes = 800000usize; let mut n07 = 0; let mut sum_target = 0.0f64;
    env.set_capabilities(1);
    for ep in 0..episodes {
        let mut s = env.reset(if ep == 0 { Some(1) } else { None });
        let eps = 1.0 + (0.05 - 1.0) * ep as f64 / episodes as f64;
        loop {
            let a = if rng.random_bool(eps) { rng.random_range(0..na) } else { qlearning::argmax(&q[s*na..s*na+na]) };
            let st = env.step(a);
            if s == 0 && a == 7 && ep > episodes - 100000 { n07 += 1; let m = q[st.obs*na..st.obs*na+na].iter().cloned().fold(f32::MIN, f32::max); sum_target += (st.reward + 0.95*m) as f64; }
            qlearning::update(&mut q, na, s, a, st.reward, st.obs, st.terminated, 0.1, 0.95);
            s = st.obs;
            if st.terminated || st.truncated { break; }
        }
        if ep % 100000 == 0 { println!("ep {ep} Q(0,3)={} Q(0,7)={} ", q[3], q[7]); }
    }
    println!("late updates of (0,7): {n07}, mean target {}", sum_target / n07 as f64);
    println!("Q(0,:) {:?}", &q[0..9]);
}
