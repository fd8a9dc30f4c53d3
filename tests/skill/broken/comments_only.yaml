# yaml-language-server: $schema=../../schemas/skill.schema.json
# nothing here yet
