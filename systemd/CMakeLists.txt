# systemd: deployment, and every install rule of the project in one place:
# `cmake --install <build>` puts navd on a robot (prefix /usr by default, see
# the top level), `cpack -G DEB` in the build directory packages the same
# files (maintainer notes: systemd/README.md).
#
# navbench is not installed: it is a developer's tool that needs ViSP and
# the benchmark sets, nothing a robot runs.
include(GNUInstallDirs)

# Debian 12 keeps units in /lib/systemd/system; later releases in /usr/lib.
# systemd.pc says which (it comes with the systemd package).
pkg_get_variable(NAVD_SYSTEMD_UNIT_DIR systemd systemdsystemunitdir)
if(NOT NAVD_SYSTEMD_UNIT_DIR)
  set(NAVD_SYSTEMD_UNIT_DIR /lib/systemd/system)
endif()

install(TARGETS navd navctl navmap nomad-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES navd.service DESTINATION ${NAVD_SYSTEMD_UNIT_DIR})
install(FILES navd.sysusers DESTINATION lib/sysusers.d RENAME navd.conf)
install(FILES navd.tmpfiles DESTINATION lib/tmpfiles.d RENAME navd.conf)
install(FILES 60-navd.rules DESTINATION lib/udev/rules.d)
# A conffile in the package (debian/conffiles): dpkg keeps local changes.
install(FILES navd.yaml DESTINATION /etc/navd)
install(FILES ${PROJECT_SOURCE_DIR}/tools/nomad-sim/cameras/nomad-camera.yaml
        DESTINATION ${CMAKE_INSTALL_DATADIR}/navd/cameras)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/tools/nomad-sim/worlds/ DESTINATION ${CMAKE_INSTALL_DATADIR}/navd/worlds
        FILES_MATCHING PATTERN "*.yaml" PATTERN previews EXCLUDE)

# The package's documentation: the README, the copyright and the Debian
# changelog (compressed as Debian wants: gzip -9n, no timestamp).
# A placeholder until the project has a list of its own.
set(NAVD_DEB_MAINTAINER "navd maintainers <navd@example.org>"
    CACHE STRING "The Debian package's Maintainer field (name <address>)")
set(NAVD_DEB_RELEASE 1)
configure_file(debian/changelog.in ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian @ONLY)
execute_process(COMMAND gzip -9nf ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian RESULT_VARIABLE gzip_rc)
if(NOT gzip_rc EQUAL 0)
  message(FATAL_ERROR "gzip failed on the Debian changelog")
endif()
set(NAVD_DOC_DIR ${CMAKE_INSTALL_DATADIR}/doc/navd)
install(FILES ${PROJECT_SOURCE_DIR}/README.md debian/copyright ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian.gz
        DESTINATION ${NAVD_DOC_DIR})
# Manual pages (summaries; each binary's --help has every option).
foreach(page navd.8 navctl.1 navmap.1 nomad-sim.1)
  string(REGEX REPLACE ".*\\.([0-9])$" "\\1" section ${page})
  configure_file(man/${page} ${CMAKE_CURRENT_BINARY_DIR}/man/${page} COPYONLY)
  execute_process(COMMAND gzip -9nf ${CMAKE_CURRENT_BINARY_DIR}/man/${page} RESULT_VARIABLE gzip_rc)
  if(NOT gzip_rc EQUAL 0)
    message(FATAL_ERROR "gzip failed on the manual page ${page}")
  endif()
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/man/${page}.gz DESTINATION ${CMAKE_INSTALL_MANDIR}/man${section})
endforeach()
# lintian's notes that do not apply to a package built outside Debian.
install(FILES debian/lintian-overrides DESTINATION ${CMAKE_INSTALL_DATADIR}/lintian/overrides RENAME navd)

# The Debian package.
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME navd)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "${NAVD_DEB_MAINTAINER}")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_STRIP_FILES ON)
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "vision-only teach-and-repeat navigation for the Nomad 200")
set(CPACK_PACKAGE_DESCRIPTION
    "navd drives a Nomad 200 mobile robot along routes an operator taught it\n"
    "once, by visual servoing on image markers (Rasmussen and Hager, AAAI-96).\n"
    "The package holds the daemon (navd, a hardened systemd service), its\n"
    "command line (navctl), the map inspector (navmap) and a simulated robot\n"
    "with rendered worlds (nomad-sim).")
string(REPLACE ";" "" CPACK_PACKAGE_DESCRIPTION "${CPACK_PACKAGE_DESCRIPTION}")
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_RELEASE ${NAVD_DEB_RELEASE})
set(CPACK_DEBIAN_PACKAGE_SECTION misc)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# systemd runs it (sysusers, tmpfiles, the unit); the worlds' posters are
# photographs from opencv-doc.
set(CPACK_DEBIAN_PACKAGE_DEPENDS "systemd")
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "opencv-doc")
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${CMAKE_CURRENT_SOURCE_DIR}/debian/conffiles ${CMAKE_CURRENT_SOURCE_DIR}/debian/postinst
    ${CMAKE_CURRENT_SOURCE_DIR}/debian/prerm ${CMAKE_CURRENT_SOURCE_DIR}/debian/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
include(CPack)
