fn main() {
    for a in std::env::args().skip(1) {
        match scenes::load_file(std::path::Path::new(&a)) {
            Ok(s) => println!("ok {}", s.name),
            Err(e) => println!("{e}"),
        }
    }
}
