# Writes CVLA_VERSION_OUT from CVLA_VERSION_IN with CVLA_GIT_VERSION set to `git describe` of
# CVLA_VERSION_SRC; included at configure time and run (cmake -P) at every build by the target
# cvla_git_version. configure_file leaves the output untouched when nothing changed, so an
# unchanged tree rebuilds nothing, and a new commit or a dirty tree rebuilds this one file.
execute_process(COMMAND git describe --always --dirty --abbrev=12
  WORKING_DIRECTORY ${CVLA_VERSION_SRC} OUTPUT_VARIABLE CVLA_GIT_VERSION
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT CVLA_GIT_VERSION)
  set(CVLA_GIT_VERSION "unknown")
endif()
configure_file(${CVLA_VERSION_IN} ${CVLA_VERSION_OUT} @ONLY)
