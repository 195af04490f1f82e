# The service's files, written by `cmake --install BUILD [--prefix DIR]` with
# the paths of that install (the prefix is known only then: --prefix changes
# it after configuring):
#   PREFIX/share/ccr/systemd/ccrd.service   the systemd unit (ExecStart = PREFIX/bin/ccrd)
#   ETC/ccrd.env                            its environment file (CCRD_OPTS, commented)
#   ETC/ccrd.json                           ccrd's config file (the DDS bridge's section)
#   ETC/cyclonedds-lab.xml                  the lab's Cyclone DDS configuration (commented)
# ETC is /etc/ccr for the prefixes /usr and /usr/local, PREFIX/etc/ccr for any
# other (a self-contained tree such as /opt/ccr). The files in ETC are a lab's
# to edit: an install never overwrites one that differs from what it would
# write; it writes its version beside it as FILE.default and says so.
#
# Included from install.cmake at configure time, it adds one install step that
# includes this file again at install time (CCR_SERVICE_INSTALLING set).
if(NOT CCR_SERVICE_INSTALLING)
  install(CODE "
    set(CCR_SERVICE_INSTALLING TRUE)
    set(CCR_SERVICE_SOURCE_DIR [[${PROJECT_SOURCE_DIR}/deploy]])
    set(CCR_SERVICE_WORK_DIR [[${PROJECT_BINARY_DIR}/service-files]])
    set(CCR_SERVICE_BINDIR [[${CMAKE_INSTALL_BINDIR}]])
    set(CCR_SERVICE_DATADIR [[${CMAKE_INSTALL_DATADIR}]])
    include([[${CMAKE_CURRENT_LIST_FILE}]])")
  return()
endif()

# ---- install time ----
function(ccr_service_full_path out dir)
  if(IS_ABSOLUTE "${dir}")
    set(${out} "${dir}" PARENT_SCOPE)
  else()
    set(${out} "${CMAKE_INSTALL_PREFIX}/${dir}" PARENT_SCOPE)
  endif()
endfunction()

ccr_service_full_path(CCR_BINDIR "${CCR_SERVICE_BINDIR}")
ccr_service_full_path(CCR_DATADIR "${CCR_SERVICE_DATADIR}/ccr")
if(CMAKE_INSTALL_PREFIX STREQUAL "/usr" OR CMAKE_INSTALL_PREFIX STREQUAL "/usr/local")
  set(CCR_ETCDIR /etc/ccr)
else()
  set(CCR_ETCDIR "${CMAKE_INSTALL_PREFIX}/etc/ccr")
endif()

# One folder per destination: the tests install one build tree into several
# at once (ctest -j).
string(SHA1 destination "$ENV{DESTDIR}|${CMAKE_INSTALL_PREFIX}")
set(CCR_SERVICE_WORK_DIR "${CCR_SERVICE_WORK_DIR}/${destination}")
file(REMOVE_RECURSE "${CCR_SERVICE_WORK_DIR}")
foreach(template ccrd.service ccrd.env ccrd.json)
  configure_file("${CCR_SERVICE_SOURCE_DIR}/${template}.in" "${CCR_SERVICE_WORK_DIR}/${template}" @ONLY)
endforeach()
configure_file("${CCR_SERVICE_SOURCE_DIR}/cyclonedds-lab.xml" "${CCR_SERVICE_WORK_DIR}/cyclonedds-lab.xml" COPYONLY)

# The unit is the install's own (not edited in place: systemctl edit makes drop-ins).
file(INSTALL "${CCR_SERVICE_WORK_DIR}/ccrd.service" DESTINATION "${CCR_DATADIR}/systemd")

# The lab's files: written when absent or unchanged; an edited one stays.
foreach(name ccrd.env ccrd.json cyclonedds-lab.xml)
  set(installed "$ENV{DESTDIR}${CCR_ETCDIR}/${name}")
  if(EXISTS "${installed}")
    file(SHA256 "${installed}" installed_hash)
    file(SHA256 "${CCR_SERVICE_WORK_DIR}/${name}" new_hash)
    if(NOT installed_hash STREQUAL new_hash)
      file(INSTALL "${CCR_SERVICE_WORK_DIR}/${name}" DESTINATION "${CCR_ETCDIR}" RENAME "${name}.default")
      message(STATUS "Kept: ${installed} (edited; this install's version is ${name}.default beside it)")
      continue()
    endif()
  endif()
  file(INSTALL "${CCR_SERVICE_WORK_DIR}/${name}" DESTINATION "${CCR_ETCDIR}")
endforeach()
