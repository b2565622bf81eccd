// Placeholder so scfl_cli has a source until the subcommands land.
namespace scfl::cli {}
