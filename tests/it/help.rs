//! Every `--help` of the `ylgs` binary, walked from `ylgs --help` through
//! every subcommand it lists, recursively: each flag and argument has help
//! text (a default or a list of values alone is not help), each page shows
//! an example, and each example — and each line of the README's command
//! block — parses as a `ylgs` command line.

use clap::Parser;

use crate::support::{repo, run_ok, ylgs};

/// The `--help` page of `ylgs PATH…`.
fn help_of(path: &[String]) -> String {
    let out = run_ok(ylgs().args(path).arg("--help"));
    String::from_utf8(out.stdout).unwrap()
}

fn indent(line: &str) -> usize {
    line.len() - line.trim_start().len()
}

/// The lines under a section title (`Commands:`, `Options:`, …) up to the
/// next line that is not indented.
fn section<'a>(page: &'a str, title: &str) -> Vec<&'a str> {
    page.lines()
        .skip_while(|l| l.trim_end() != title)
        .skip(1)
        .take_while(|l| l.trim().is_empty() || indent(l) > 0)
        .collect()
}

/// The subcommands a page lists, `help` left out.
fn subcommands(page: &str) -> Vec<String> {
    section(page, "Commands:")
        .into_iter()
        .filter(|l| indent(l) == 2)
        .filter_map(|l| l.split_whitespace().next())
        .filter(|&name| name != "help")
        .map(str::to_owned)
        .collect()
}

/// A help line that says only a default, the values or aliases, not what
/// the flag is for.
fn is_annotation(text: &str) -> bool {
    let t = text.trim();
    t.starts_with("[default:")
        || t.starts_with("[possible values:")
        || t.starts_with("[aliases:")
        || t.starts_with("[env:")
        || t.starts_with("Possible values:")
        || t.starts_with("- ")
}

/// The flags and arguments of a page with no help text, by their spec
/// (`--json`, `<FILE>`). Handles both of clap's layouts: help on the
/// flag's line, or on the lines below it, indented further.
fn blank_flags(page: &str) -> Vec<String> {
    let mut blank = Vec::new();
    for title in ["Options:", "Arguments:"] {
        let mut current: Option<(String, bool)> = None;
        for line in section(page, title) {
            let t = line.trim();
            let entry = (1..=6).contains(&indent(line)) && t.starts_with(['-', '<', '[']);
            if entry {
                if let Some((spec, false)) = current.take() {
                    blank.push(spec);
                }
                let (spec, help) = t.split_once("  ").unwrap_or((t, ""));
                let has = !help.trim().is_empty() && !is_annotation(help);
                current = Some((spec.trim().to_owned(), has));
            } else if let Some((_, has)) = current.as_mut()
                && !t.is_empty()
                && !is_annotation(t)
            {
                *has = true;
            }
        }
        if let Some((spec, false)) = current {
            blank.push(spec);
        }
    }
    blank
}

/// The example command lines a page shows: the `ylgs …` lines after its
/// first line that starts with "Example".
fn examples(page: &str) -> Vec<String> {
    page.lines()
        .skip_while(|l| !l.starts_with("Example"))
        .skip(1)
        .map(str::trim)
        .filter(|l| l.starts_with("ylgs"))
        .map(str::to_owned)
        .collect()
}

/// A shell line's `ylgs` commands as argument lists: comments, `&`, `>`
/// redirections and quotes handled as sh does for these simple lines.
fn commands_of(line: &str) -> Vec<Vec<String>> {
    let mut commands = vec![Vec::new()];
    let mut word: Option<String> = None;
    let mut quote: Option<char> = None;
    let mut redirect = false;
    for c in line.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => word.get_or_insert_with(String::new).push(c),
            (None, '\'' | '"') => {
                quote = Some(c);
                word.get_or_insert_with(String::new);
            }
            (None, '#') if word.is_none() => break,
            (None, c) if c.is_whitespace() => {
                if let Some(w) = word.take()
                    && !std::mem::take(&mut redirect)
                {
                    commands.last_mut().unwrap().push(w);
                }
            }
            (None, '&' | '|' | ';') if word.is_none() => commands.push(Vec::new()),
            (None, '>') if word.is_none() => redirect = true,
            (None, c) => word.get_or_insert_with(String::new).push(c),
        }
    }
    if let Some(w) = word
        && !redirect
    {
        commands.last_mut().unwrap().push(w);
    }
    commands
        .into_iter()
        .filter(|c| c.first().is_some_and(|w| w == "ylgs"))
        .collect()
}

/// Why an example does not parse as a `ylgs` command line, if it does not.
fn parse_problem(line: &str) -> Option<String> {
    let commands = commands_of(line);
    if commands.is_empty() {
        return Some(format!("{line:?}: no ylgs command in it"));
    }
    commands.into_iter().find_map(|args| {
        ylgs::cli::Cli::try_parse_from(&args)
            .err()
            .map(|e| format!("{line:?}: {}", e.to_string().lines().next().unwrap_or("")))
    })
}

/// The problems of one page: blank flags, no example, examples that do
/// not parse.
fn page_problems(name: &str, page: &str) -> Vec<String> {
    let mut problems: Vec<String> = blank_flags(page)
        .into_iter()
        .map(|spec| format!("{name}: {spec} has no help"))
        .collect();
    let examples = examples(page);
    if examples.is_empty() {
        problems.push(format!("{name}: no example in --help"));
    }
    problems.extend(
        examples
            .iter()
            .filter_map(|e| parse_problem(e))
            .map(|p| format!("{name}: example {p}")),
    );
    problems
}

#[test]
fn every_help_page_has_help_on_every_flag_and_an_example() {
    let mut problems = Vec::new();
    let mut walked = Vec::new();
    let mut todo: Vec<Vec<String>> = vec![Vec::new()];
    while let Some(path) = todo.pop() {
        let page = help_of(&path);
        let name = format!("ylgs {}", path.join(" "));
        problems.extend(page_problems(name.trim_end(), &page));
        for sub in subcommands(&page) {
            let mut p = path.clone();
            p.push(sub);
            todo.push(p);
        }
        walked.push(name);
    }
    // The walk reached the nested pages (`calibrate camera`, `layout
    // generate rings`, …), not only the top.
    for page in [
        "ylgs calibrate camera",
        "ylgs calibrate range",
        "ylgs layout generate rings",
        "ylgs probe galvo",
        "ylgs report",
    ] {
        assert!(
            walked.iter().any(|w| w == page),
            "{page} not walked: {walked:?}"
        );
    }
    assert!(
        walked.len() >= 30,
        "only {} pages: {walked:?}",
        walked.len()
    );
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_checker_finds_a_blank_flag_a_missing_example_and_a_bad_one() {
    // One-line layout: `--json` and `--runs` (a default alone) are blank.
    let page = "Do something\n\nUsage: ylgs x [OPTIONS] <FILE>\n\nArguments:\n  <FILE>  \
                The file\n\nOptions:\n      --json\n      --runs <RUNS>  [default: 60]\n      \
                --seed <SEED>  The seed [default: 1]\n  -h, --help     Print help\n";
    assert_eq!(
        page_problems("ylgs x", page),
        [
            "ylgs x: --json has no help",
            "ylgs x: --runs <RUNS> has no help",
            "ylgs x: no example in --help"
        ]
    );
    // Next-line layout: help below the flag; `--pairs` has none.
    let page = "Usage: ylgs x\n\nOptions:\n      --pairs <PAIRS>\n\n      --save\n          \
                Save it\n\n  -h, --help\n          Print help\n\nExample:\n  ylgs info --json\n  \
                ylgs info --no-such-flag\n";
    let problems = page_problems("ylgs x", page);
    assert_eq!(problems.len(), 2, "{problems:?}");
    assert_eq!(problems[0], "ylgs x: --pairs <PAIRS> has no help");
    assert!(problems[1].contains("--no-such-flag"), "{problems:?}");
}

#[test]
fn shell_lines_split_into_ylgs_commands() {
    assert_eq!(
        commands_of("ylgs emulate galvo --link /tmp/g & ylgs probe galvo --port /tmp/g  # x"),
        [
            vec!["ylgs", "emulate", "galvo", "--link", "/tmp/g"],
            vec!["ylgs", "probe", "galvo", "--port", "/tmp/g"]
        ]
    );
    assert_eq!(
        commands_of("ylgs calibrate camera --images 'a b/*.jpg' > out.json"),
        [vec!["ylgs", "calibrate", "camera", "--images", "a b/*.jpg"]]
    );
}

#[test]
fn every_readme_example_parses() {
    let readme = std::fs::read_to_string(repo("README.md")).unwrap();
    let block: Vec<&str> = readme
        .lines()
        .skip_while(|l| !l.starts_with("Other commands"))
        .skip_while(|l| !l.starts_with("```sh"))
        .skip(1)
        .take_while(|l| !l.starts_with("```"))
        .filter(|l| l.starts_with("ylgs"))
        .collect();
    assert!(block.len() >= 20, "{} ylgs lines in the block", block.len());
    let problems: Vec<String> = block.iter().filter_map(|l| parse_problem(l)).collect();
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
