//! JUnit XML reports of the CI gate (`check --junit`), written with
//! `quick-junit`: one `<testsuites name="forcesweep">` holding one suite of
//! test cases, each passing or with a `<failure>` (message and body).
//!
//! Names and messages come from study files and folder names, so they may
//! hold any character. `quick-junit` escapes `&<>"'` and removes the C0
//! control characters and ANSI escape sequences, but passes U+FFFE and
//! U+FFFF through unchanged, and XML 1.0 cannot hold those at all (not even
//! as character references), so a report naming one would not parse. Every
//! string is therefore made safe first ([`xml_safe`]): each character XML
//! 1.0 cannot hold, and every other control character, becomes U+FFFD, so
//! the reader sees that something was there.

use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};

/// One test case of a report.
#[derive(Clone, Debug, PartialEq)]
pub struct JunitCase {
    /// `classname` (study and gain set).
    pub class: String,
    /// `name` (the run, or what the case gates).
    pub name: String,
    /// For a failing case: the failure's message and its body.
    pub failure: Option<(String, String)>,
}

/// Whether XML 1.0 can hold `c` (its `Char` production).
fn is_xml_char(c: char) -> bool {
    matches!(c, '\t' | '\n' | '\r' | '\u{20}'..='\u{D7FF}' | '\u{E000}'..='\u{FFFD}' | '\u{10000}'..)
}

/// `s` with every character XML 1.0 cannot hold, and every control
/// character other than tab and line breaks, replaced by U+FFFD.
pub fn xml_safe(s: &str) -> String {
    s.chars()
        .map(|c| if is_xml_char(c) && (!c.is_control() || matches!(c, '\t' | '\n' | '\r')) { c } else { '\u{FFFD}' })
        .collect()
}

/// The report of the suite `suite` with `cases`, as XML text.
pub fn junit_xml(suite: &str, cases: &[JunitCase]) -> Result<String, quick_junit::SerializeError> {
    let mut s = TestSuite::new(xml_safe(suite));
    for c in cases {
        let status = match &c.failure {
            None => TestCaseStatus::success(),
            Some((message, body)) => {
                let mut st = TestCaseStatus::non_success(NonSuccessKind::Failure);
                st.set_message(xml_safe(message));
                st.set_description(xml_safe(body));
                st
            }
        };
        let mut case = TestCase::new(xml_safe(&c.name), status);
        case.set_classname(xml_safe(&c.class));
        s.add_test_case(case);
    }
    let mut report = Report::new("forcesweep");
    report.add_test_suite(s);
    report.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_characters_give_a_report_that_parses_back() {
        let odd = "g&<>\"' é ü 漢 \u{1}\u{1b}[31m\u{7f}\u{85}\u{FFFE}\u{FFFF}\u{0}end";
        let cases = vec![
            JunitCase { class: format!("s.{odd}"), name: "run 0 (seed 1)".into(), failure: None },
            JunitCase {
                class: "s.g".into(),
                name: format!("run 1 {odd}"),
                failure: Some((format!("m {odd}"), format!("body {odd} ]]> reproduce"))),
            },
        ];
        let xml = junit_xml(&format!("suite {odd}"), &cases).unwrap();
        // Every character of the document is one XML 1.0 can hold.
        let bad: Vec<char> = xml.chars().filter(|c| !is_xml_char(*c)).collect();
        assert!(bad.is_empty(), "{bad:?} in {xml}");
        let back = Report::deserialize_from_str(&xml).unwrap();
        assert_eq!((back.tests, back.failures), (2, 1));
        let suite = &back.test_suites[0];
        let safe = xml_safe(odd);
        assert_eq!(suite.name.as_str(), format!("suite {safe}"));
        assert_eq!(suite.test_cases[0].classname.as_ref().unwrap().as_str(), format!("s.{safe}"));
        assert_eq!(suite.test_cases[1].name.as_str(), format!("run 1 {safe}"));
        match &suite.test_cases[1].status {
            TestCaseStatus::NonSuccess { message, description, .. } => {
                assert_eq!(message.as_ref().unwrap().as_str(), format!("m {safe}"));
                assert_eq!(description.as_ref().unwrap().as_str(), format!("body {safe} ]]> reproduce"));
            }
            other => panic!("{other:?}"),
        }
        // What XML cannot hold is marked, not dropped; the rest is kept.
        assert_eq!(safe, "g&<>\"' é ü 漢 \u{FFFD}\u{FFFD}[31m\u{FFFD}\u{FFFD}\u{FFFD}\u{FFFD}\u{FFFD}end");
    }
}
