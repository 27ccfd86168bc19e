fn main() {
    let p = std::env::args().nth(1).unwrap();
    let s = lifebuoy_core::darknet::NetworkSpec::from_cfg(&std::fs::read_to_string(p).unwrap())
        .unwrap();
    print!("{}", s.summary());
}
