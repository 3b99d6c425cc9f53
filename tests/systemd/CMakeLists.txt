# The install rules, the hardened unit and the Debian package, checked on
# the built tree (after a full build: the package holds every binary).
add_test(NAME navd_install COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_install.sh ${PROJECT_BINARY_DIR})
# Missing tools (systemd-analyze, cpack's dpkg-shlibdeps and file): skipped,
# saying which; tools/setup.sh installs them.
set_tests_properties(navd_install PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
